# roboloc's IMU-driven process model (docs/imu.md) on the simulated scenario "gradual_turns":
# the same sensors as examples/sim/gradual_turns.yaml (the peer-equivalent 15-state EKF), but the
# gyro and accelerometer of /imu/data drive the prediction (strapdown on SO(3)) instead of being
# fused as measurements; its AHRS yaw is still fused, as an orientation measurement.
#   roboloc simulate gradual_turns --output sim.bag
#   roboloc run examples/imu/gradual_turns.yaml --bag sim.bag --output fused.tum
ekf_filter_node:
  ros__parameters:
    frequency: 30.0
    sensor_timeout: 0.1
    two_d_mode: true
    map_frame: map
    odom_frame: odom
    base_link_frame: base_link
    world_frame: map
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
                  false, false, true,
                  false, false, false,
                  false, false, false,
                  false, false, false]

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
