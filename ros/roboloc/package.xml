<?xml version="1.0"?>
<!-- The roboloc ROS 1 package: lets rosrun and roslaunch find roboloc's nodes (docs/ros1.md).
     Its executables only start the roboloc command; roboloc itself is installed with pip (or
     `make setup` in this repository), and the ROS 1 Python packages it uses come from Debian. -->
<package format="2">
  <name>roboloc</name>
  <version>0.1.0</version>
  <description>
    Launchers for roboloc's live ROS 1 nodes: ekf_localization_node, ukf_localization_node and
    navsat_transform_node, drop-ins for robot_localization's nodes of the same names.
  </description>
  <maintainer email="roboloc@users.noreply.github.com">roboloc developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
