# roboloc / robot_localization EKF for the simulated scenario "kidnap".
# Run it yourself:
#   roboloc simulate kidnap --output sim.bag
#   roboloc run examples/sim/kidnap.yaml --bag sim.bag --output fused.tum
# Sensors of the simulated robot (see docs/simulation.md):
#   /wheel/odom  nav_msgs/Odometry 50 Hz, twist in base_link (vx, vyaw fused; vy = 0 for a
#                differential drive); 2 % speed and -3 % yaw-rate scale error, not in its covariance
#   /imu/data    sensor_msgs/Imu 50 Hz in imu_link (base_link -> imu_link on /tf_static): AHRS
#                yaw with a slowly drifting heading, gyro yaw rate, forward acceleration
#   /gps/pose    geometry_msgs/PoseWithCovarianceStamped 5 Hz in map, 0.5 m noise, no multipath
# The kidnap: at t = 35 s the robot is carried 10.8 m away and turned by 115 degrees while the
# wheels keep reporting motion.  No sensor has a rejection threshold here, on purpose: a gate
# would reject every fix and AHRS heading after the kidnap forever (they all disagree with the
# estimate by far more than 4 sigma), so the estimate would never come back.  Without a gate the
# AHRS heading and the fixes pull it back within a few seconds (docs/simulation.md).
# That includes roboloc's default pose gate (docs/reliability.md), turned off below: left on,
# it rejects the first five fixes and AHRS headings after the kidnap before re-admitting them
# (gate_recovery_count), and the estimate comes back 0.8 s later.
ekf_filter_node:
  ros__parameters:
    frequency: 30.0
    sensor_timeout: 0.1
    two_d_mode: true
    map_frame: map
    odom_frame: odom
    base_link_frame: base_link
    world_frame: map
    # the fixes arrive 100 ms late: fuse them in stamp order by replaying the last second
    smooth_lagged_data: true
    history_length: 1.0
    # no gate at all, not even roboloc's default one (see above)
    default_pose_rejection_probability: 0.0

    odom0: /wheel/odom
    odom0_config: [false, false, false,
                   false, false, false,
                   true,  true,  false,
                   false, false, true,
                   false, false, false]

    imu0: /imu/data
    imu0_config: [false, false, false,
                  false, false, true,
                  false, false, false,
                  false, false, true,
                  true,  false, false]
    imu0_remove_gravitational_acceleration: true

    pose0: /gps/pose
    pose0_config: [true,  true,  false,
                   false, false, false,
                   false, false, false,
                   false, false, false,
                   false, false, false]

    process_noise_covariance: [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04,
                               0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
    initial_estimate_covariance: [0.01, 0.01, 1e-9, 1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9,
                                  1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9]
