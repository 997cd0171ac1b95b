# roboloc EKF for the simulated scenario "parked": the peer's 15 variables plus the IMU's bias
# blocks and zero-velocity updates (docs/config.md): parked, the wheels and the IMU agree that the
# robot stands still, zero velocity and rate are fused, and the gyro reading is all bias.
# examples/sim/parked_peer.yaml is this file without the bias and zero-velocity keys.
# Run it yourself:
#   roboloc simulate parked --output sim.bag
#   roboloc run examples/sim/parked.yaml --bag sim.bag --output fused.tum
# Sensors of the simulated robot (see docs/simulation.md):
#   /wheel/odom  nav_msgs/Odometry 50 Hz, twist in base_link (vx, vyaw fused; vy = 0 for a
#                differential drive); 2 % speed and -3 % yaw-rate scale error, not in its
#                covariance; exactly 0 while the robot is parked (stops of 20-60 s)
#   /imu/data    sensor_msgs/Imu 50 Hz in imu_link (yawed 90 degrees on /tf_static): gyro with a
#                turn-on bias of 0.3 deg/s per axis, accelerometer with 0.05 m/s^2, both with
#                random walks; its (drifting) AHRS yaw is not fused, its gyro yaw rate and
#                forward acceleration are
#   /gps/pose    geometry_msgs/PoseWithCovarianceStamped 5 Hz in map, 0.5 m noise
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

    odom0: /wheel/odom
    odom0_config: [false, false, false,
                   false, false, false,
                   true,  true,  false,
                   false, false, true,
                   false, false, false]

    imu0: /imu/data
    imu0_config: [false, false, false,
                  false, false, false,
                  false, false, false,
                  false, false, true,
                  true,  false, false]
    imu0_remove_gravitational_acceleration: true
    # roboloc's extensions: the gyro and accelerometer bias blocks, and zero-velocity updates
    # with their default thresholds (wheels below 1 cm/s and 0.01 rad/s, gyro below 0.1 rad/s,
    # accelerometer within 0.5 m/s^2 of g, for 1 s)
    imu0_gyro_bias: true
    imu0_accel_bias: true
    zero_velocity_update: true

    pose0: /gps/pose
    pose0_config: [true,  true,  false,
                   false, false, false,
                   false, false, false,
                   false, false, false,
                   false, false, false]
    pose0_rejection_threshold: 4.0

    process_noise_covariance: [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04,
                               0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
    initial_estimate_covariance: [0.01, 0.01, 1e-9, 1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9,
                                  1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9]
