# roboloc / robot_localization dual-filter GPS setup for the simulated scenario "gps_navsat":
# robot_localization's dual_ekf_navsat_example layout (an odom-frame filter, a map-frame filter
# and navsat_transform) as one ROS 2 parameter file.  roboloc runs all three nodes over one log:
#   roboloc simulate gps_navsat --output sim.bag
#   roboloc run examples/sim/gps_navsat.yaml --bag sim.bag --output fused.tum
# Sensors of the simulated robot (see docs/simulation.md):
#   /wheel/odom  nav_msgs/Odometry 50 Hz, twist in base_link; 2 % speed and -3 % yaw-rate scale
#                error, not in its covariance
#   /imu/data    sensor_msgs/Imu 50 Hz in imu_link (base_link -> imu_link on /tf_static): AHRS yaw
#                (ENU, slowly drifting), gyro yaw rate, forward acceleration
#   /gps/fix     sensor_msgs/NavSatFix 5 Hz in frame gps (base_link -> gps on /tf_static, the
#                antenna 0.2 m behind and 0.6 m above base_link), 1 m horizontal noise; NO_FIX
#                from t = 60 s to 75 s; 30 m multipath jumps at t = 35-37 s and 90-92 s
# The simulated map frame has its origin at the datum below with x east, y north.
ekf_filter_node_odom:
  ros__parameters:
    frequency: 30.0
    sensor_timeout: 0.1
    two_d_mode: true
    map_frame: map
    odom_frame: odom
    base_link_frame: base_link
    world_frame: odom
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
                  false, false, true,
                  false, false, false,
                  false, false, true,
                  true,  false, false]
    imu0_remove_gravitational_acceleration: true
    process_noise_covariance: [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04,
                               0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
    initial_estimate_covariance: [0.01, 0.01, 1e-9, 1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9,
                                  1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9]

ekf_filter_node_map:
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
    # the navsat transform's output: GPS positions in the map frame
    odom1: odometry/gps
    odom1_config: [true,  true,  false,
                   false, false, false,
                   false, false, false,
                   false, false, false,
                   false, false, false]
    odom1_pose_rejection_threshold: 4.0
    imu0: /imu/data
    imu0_config: [false, false, false,
                  false, false, true,
                  false, false, false,
                  false, false, true,
                  true,  false, false]
    imu0_remove_gravitational_acceleration: true
    process_noise_covariance: [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04,
                               0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
    initial_estimate_covariance: [0.01, 0.01, 1e-9, 1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9,
                                  1e-9, 1e-9, 0.01, 0.01, 0.01, 1e-9]

navsat_transform:
  ros__parameters:
    frequency: 10.0
    delay: 0.0
    magnetic_declination_radians: 0.0
    yaw_offset: 0.0
    zero_altitude: true
    publish_filtered_gps: true
    # the robot starts at the map origin facing east: the datum fixes the map frame on the Earth
    wait_for_datum: true
    datum: [51.423964, 5.494271, 0.0]
    # roboloc: topics (the peer remaps gps/fix and imu/data in its launch file)
    gps_topic: /gps/fix
    imu_topic: /imu/data
    # roboloc: a fix more than 10 m from the map filter's estimate is a jump (multipath)
    gps_jump_rejection_radius: 10.0
