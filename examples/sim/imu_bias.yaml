# roboloc EKF for the simulated scenario "imu_bias": the peer's 15 variables plus the IMU's gyro
# and accelerometer bias blocks (imu0_gyro_bias_x/_y/_z, imu0_accel_bias_x/_y/_z; docs/config.md,
# "IMU bias blocks", defaults from consumer MEMS data sheets). examples/sim/imu_bias_peer.yaml is
# this file without the two bias keys (its row in the demo table, on the same messages).
# Run it yourself:
#   roboloc simulate imu_bias --output sim.bag
#   roboloc run examples/sim/imu_bias.yaml --bag sim.bag --output fused.tum
# Sensors of the simulated robot (see docs/simulation.md):
#   /wheel/odom  nav_msgs/Odometry 50 Hz, twist in base_link (vx, vyaw fused; vy = 0 for a
#                differential drive); 2 % speed and -3 % yaw-rate scale error, not in its covariance
#   /imu/data    sensor_msgs/Imu 50 Hz in imu_link (yawed 90 degrees on /tf_static): gyro with a
#                turn-on bias of 0.3 deg/s per axis, accelerometer with 0.05 m/s^2, both with
#                random walks; its (drifting) AHRS yaw is not fused, its gyro yaw rate and
#                forward acceleration are
#   /gps/pose    geometry_msgs/PoseWithCovarianceStamped 5 Hz in map, 0.5 m noise, no fix from
#                t = 45 s to t = 105 s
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
    # roboloc's extension: estimate the gyro and accelerometer biases (in imu_link's axes)
    imu0_gyro_bias: true
    imu0_accel_bias: true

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
