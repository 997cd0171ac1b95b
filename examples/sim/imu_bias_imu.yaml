# roboloc's IMU-driven process model (docs/imu.md) for the simulated scenario "imu_bias_imu" (the
# messages of "imu_bias"): the gyro and accelerometer of /imu/data drive the prediction
# (strapdown on SO(3), bias-corrected by the IMU's bias states imu0_gyro_bias_* and
# imu0_accel_bias_*), the wheels and the position fixes correct it. Its row in the demo table
# stands beside imu_bias_peer's (the peer's 15 variables, the same messages) and imu_bias's (the
# bias blocks on the peer's kinematics). The same file as examples/imu/imu_bias.yaml.
#   roboloc simulate imu_bias_imu --output sim.bag
#   roboloc run examples/sim/imu_bias_imu.yaml --bag sim.bag --output fused.tum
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
    process_model: imu
    process_model_imu: imu0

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
                  false, false, false,
                  false, false, false]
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

    # driven by the IMU only the position and velocity entries act (docs/imu.md); the position's
    # absorbs what nothing models (the wheels' 2 % speed and -3 % yaw-rate scale errors). The
    # peer's 0.05 left the position NEES below its bounds (0.66-0.90 on seeds 1-3), 0 far above
    # (148); 0.01 is inside on seeds 1-3 (README, "IMU-driven process model")
    process_noise_covariance: [0.01, 0.01, 0.012, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04,
                               0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
    initial_estimate_covariance: [0.01, 0.01, 1e-9, 1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9,
                                  1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9]
