# roboloc EKF for the simulated scenario "spin_up": a planar state WITH ANGULAR ACCELERATION.
# Run it yourself:
#   roboloc simulate spin_up --output spin_up.bag
#   roboloc run examples/sim/spin_up.yaml --bag spin_up.bag --output fused.csv
# The same file without the state_variables line is examples/angular_acceleration/spin_up_peer.yaml
# (robot_localization's 15 variables); examples/angular_acceleration/README.md compares both.
# Sensors of the simulated robot (see docs/simulation.md):
#   /wheel/odom  nav_msgs/Odometry 10 Hz (vx, vyaw fused; vy = 0 for a differential drive);
#                0.03 rad/s yaw-rate noise, 2 % speed and -3 % yaw-rate scale error
#   /gps/pose    geometry_msgs/PoseWithCovarianceStamped 5 Hz in map, 0.5 m noise
ekf_filter_node:
  ros__parameters:
    frequency: 30.0
    sensor_timeout: 0.1
    two_d_mode: true
    # roboloc's extension: the planar state plus the yaw acceleration (ayaw), which the motion
    # model integrates into the yaw rate (vyaw += ayaw dt) and the heading
    state_variables: [x, y, yaw, vx, vy, vyaw, ax, ay, ayaw]
    # with ayaw in the state the yaw rate changes through it: its own random walk (the vyaw
    # entry of process_noise_covariance, the peer's default 0.02) is set to 0 and ayaw's noise
    # is 0.02 rad^2/s^5. Chosen on one spin_up log (0.25 rad/s^2, seed 1) from a grid; checked
    # on others (benchmarks/bench_angular_acceleration.py)
    angular_acceleration_process_noise: [0.02, 0.02, 0.02]
    process_noise_covariance: [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04,
                               0.01, 0.01, 0.0, 0.01, 0.01, 0.015]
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
    pose0_rejection_threshold: 4.0

    initial_estimate_covariance: [0.01, 0.01, 1e-9, 1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9,
                                  1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9]
