# robot_localization EKF (its 15 variables, two_d_mode) for the simulated scenario "spin_up".
# Run it yourself:
#   roboloc simulate spin_up --output spin_up.bag
#   roboloc run examples/angular_acceleration/spin_up_peer.yaml --bag spin_up.bag --output fused.csv
# examples/sim/spin_up.yaml is this file plus a state with angular acceleration (ayaw);
# examples/angular_acceleration/README.md compares both.
# Sensors of the simulated robot (see docs/simulation.md):
#   /wheel/odom  nav_msgs/Odometry 10 Hz (vx, vyaw fused; vy = 0 for a differential drive);
#                0.03 rad/s yaw-rate noise, 2 % speed and -3 % yaw-rate scale error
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
