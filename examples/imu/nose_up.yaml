# roboloc's IMU-driven process model (docs/imu.md) on the simulated "nose_up" run: the body
# pitches through +90 degrees and back through -90 (roboloc.sim.nose_up); the IMU's gyro and
# accelerometer drive the prediction, a pose sensor (position and full orientation, 10 Hz)
# corrects it.  The peer's Euler-rate model cannot follow this (1 / cos(pitch)).
ekf_filter_node:
  ros__parameters:
    frequency: 50.0
    sensor_timeout: 0.1
    two_d_mode: false
    map_frame: map
    odom_frame: odom
    base_link_frame: base_link
    world_frame: map

    process_model: imu
    process_model_imu: imu0

    # the driving IMU: its gyro and accelerometer are the prediction's input (no orientation)
    imu0: /imu/data
    imu0_config: [false, false, false,
                  false, false, false,
                  false, false, false,
                  false, false, false,
                  false, false, false]

    pose0: /pose
    pose0_config: [true,  true,  true,
                   true,  true,  true,
                   false, false, false,
                   false, false, false,
                   false, false, false]

    # with the IMU model, only the position and velocity entries are used (and all of them if
    # the IMU falls silent): unmodelled forces on top of the accelerometer's noise
    process_noise_covariance: [0.001, 0.001, 0.001, 0.03, 0.03, 0.06, 0.001, 0.001, 0.001,
                               0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
    initial_estimate_covariance: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01,
                                  0.01, 0.01, 0.01, 0.01, 0.01, 0.01]
