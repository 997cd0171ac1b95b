# Two filters and a navsat transform over robot_localization's test1.bag (a Clearpath Husky
# driving around a parking lot, with a GPS on /fix and a tilted IMU on /imu/data).
#
# This is the peer's dual_ekf_navsat_example.yaml layout (ROS 1 rosparam YAML, one key per node)
# with the topics of that bag.  Run it with
#
#   roboloc run examples/gps/dual_ekf_navsat_test1.yaml --bag ../shared/data/robot_localization/test1.bag
#
# ekf_se_odom is the continuous odom-frame filter, ekf_se_map the map-frame filter that also fuses
# GPS, navsat_transform turns the fixes into map-frame positions.  docs/gps.md explains each part.

ekf_se_odom:
  frequency: 30
  sensor_timeout: 0.1
  two_d_mode: false
  transform_time_offset: 0.0
  transform_timeout: 0.0
  print_diagnostics: true
  debug: false

  map_frame: map
  odom_frame: odom
  base_link_frame: base_link
  world_frame: odom

  # the Husky's wheel odometry: forward, sideways and vertical speed, yaw rate
  odom0: /husky_velocity_controller/odom
  odom0_config: [false, false, false,
                 false, false, false,
                 true,  true,  true,
                 false, false, true,
                 false, false, false]
  odom0_queue_size: 10
  odom0_nodelay: true
  odom0_differential: false
  odom0_relative: false

  # roll and pitch, the angular rates and the accelerations of the IMU; not its yaw, which is
  # far off on this robot (see docs/gps.md)
  imu0: /imu/data
  imu0_config: [false, false, false,
                true,  true,  false,
                false, false, false,
                true,  true,  true,
                true,  true,  true]
  imu0_nodelay: false
  imu0_differential: false
  imu0_relative: false
  imu0_queue_size: 10
  imu0_remove_gravitational_acceleration: true

  use_control: false

  process_noise_covariance: [0.001,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0, 0.001,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0, 0.001,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,   0.3,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,   0.3,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,  0.01,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,   0.5,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,   0.5,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,   0.1,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3]

  initial_estimate_covariance: [1e-09,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0, 1e-09,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0, 1e-09,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     1,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     1,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0, 1e-09,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1]

ekf_se_map:
  frequency: 30
  sensor_timeout: 0.1
  two_d_mode: false
  transform_time_offset: 0.0
  transform_timeout: 0.0
  print_diagnostics: true
  debug: false

  map_frame: map
  odom_frame: odom
  base_link_frame: base_link
  world_frame: map

  # the Husky's wheel odometry: forward, sideways and vertical speed, yaw rate
  odom0: /husky_velocity_controller/odom
  odom0_config: [false, false, false,
                 false, false, false,
                 true,  true,  true,
                 false, false, true,
                 false, false, false]
  odom0_queue_size: 10
  odom0_nodelay: true
  odom0_differential: false
  odom0_relative: false

  # GPS positions from the navsat transform below, already in the map frame
  odom1: odometry/gps
  odom1_config: [true,  true,  false,
                 false, false, false,
                 false, false, false,
                 false, false, false,
                 false, false, false]
  odom1_queue_size: 10
  odom1_nodelay: true
  odom1_differential: false
  odom1_relative: false
  # innovation gate for fixes, in standard deviations
  odom1_pose_rejection_threshold: 5.0

  # roll and pitch, the angular rates and the accelerations of the IMU; not its yaw, which is
  # far off on this robot (see docs/gps.md)
  imu0: /imu/data
  imu0_config: [false, false, false,
                true,  true,  false,
                false, false, false,
                true,  true,  true,
                true,  true,  true]
  imu0_nodelay: true
  imu0_differential: false
  imu0_relative: false
  imu0_queue_size: 10
  imu0_remove_gravitational_acceleration: true

  use_control: false

  process_noise_covariance: [    1,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     1,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0, 0.001,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,   0.3,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,   0.3,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,  0.01,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,   0.5,     0,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,   0.5,     0,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,   0.1,     0,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3,     0,
                                 0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,   0.3]

  initial_estimate_covariance: [    1,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     1,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0, 1e-09,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     1,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     1,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0, 1e-09,     0,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1,     0,
                                    0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     0,     1]

navsat_transform:
  frequency: 30
  delay: 3.0
  # declination near Boston (42.38 N, -71.15 E) in 2015 was about -14.6 degrees
  magnetic_declination_radians: -0.2548
  yaw_offset: 0.0
  zero_altitude: true
  broadcast_utm_transform: true
  publish_filtered_gps: true
  use_odometry_yaw: false
  wait_for_datum: false
  # roboloc: topics (the peer remaps gps/fix and imu/data in its launch file)
  gps_topic: /fix
  imu_topic: /imu/data
  # roboloc: the IMU's yaw on this robot is off by about 1.9 rad, varying with heading, so the
  # heading comes from the GPS course over ground once the robot has moved 10 m
  use_gps_course: true
  gps_course_min_distance: 10.0
  # roboloc: a fix more than 15 m from the current estimate is a jump (multipath), rejected
  gps_jump_rejection_radius: 15.0

# roboloc: what the peer's launch file would start as static_transform_publisher nodes
# ("x y z yaw pitch roll parent child").  The IMU mount is the one of the peer's bag1 test; the
# antenna position on this Husky is not known, so it is put at the robot's origin explicitly.
static_transforms:
  base_link_to_imu: "0 -0.3 0.52 -1.570796327 0 1.570796327 base_link imu_link"
  base_link_to_gps: "0 0 0 0 0 0 base_link gps"
