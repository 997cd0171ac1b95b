# roboloc / robot_localization EKF for the simulated scenario "consistency".
# Run it yourself:
#   roboloc simulate consistency --output sim.bag
#   roboloc run examples/sim/consistency.yaml --bag sim.bag --output fused.tum
#
# Every noise parameter here equals the simulator's true value (roboloc.sim.scenarios), so the
# filter's covariance should match its real error: the mean position NEES must fall inside its
# 95 % chi-square bounds (docs/evaluation.md).  tests/sim/test_consistency_config.py checks that
# these numbers and the simulator's agree.
#   truth        a differential drive whose forward speed and yaw rate are random walks driven by
#                white acceleration noise: 0.004 m^2/s^3 (vx) and 0.0004 rad^2/s^3 (vyaw), and
#                nothing else -> process noise 0.004 on vx, 0.0004 on vyaw, zero elsewhere
#   /wheel/odom  50 Hz twist with white noise 0.1 m/s (vx), 0.02 m/s (vy), 0.05 rad/s (vyaw),
#                exactly the variances in its covariance; no scale error, no slip
#   /gps/pose    5 Hz position with white noise 0.5 m, exactly its covariance; no outage, no
#                multipath, so no rejection threshold
# The robot starts exactly at the initial state (the origin, heading +x), hence the tiny initial
# covariance of the pose.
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

    odom0: /wheel/odom
    odom0_config: [false, false, false,
                   false, false, false,
                   true,  true,  false,
                   false, false, true,
                   false, false, false]

    pose0: /gps/pose
    pose0_config: [true,  true,  false,
                   false, false, false,
                   false, false, false,
                   false, false, false,
                   false, false, false]

    process_noise_covariance: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.004, 0.0, 0.0,
                               0.0, 0.0, 0.0004, 0.0, 0.0, 0.0]
    initial_estimate_covariance: [1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9,
                                  1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]
