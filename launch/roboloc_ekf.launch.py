"""ROS 2 launch file: roboloc's live filter node in place of robot_localization's ekf_node.

    ros2 launch launch/roboloc_ekf.launch.py params_file:=my_ekf.yaml node_name:=ekf_filter_node

``roboloc`` must be on PATH (the virtualenv it is installed in, see docs/ros2.md).  The node gets
the parameters of ``params_file`` under ``node_name`` and the launch's ``use_sim_time``.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration


def generate_launch_description() -> LaunchDescription:
    params_file = LaunchConfiguration("params_file")
    node_name = LaunchConfiguration("node_name")
    use_sim_time = LaunchConfiguration("use_sim_time")
    return LaunchDescription(
        [
            DeclareLaunchArgument("params_file", description="the filter's ROS 2 parameter file"),
            DeclareLaunchArgument("node_name", default_value="ekf_filter_node"),
            DeclareLaunchArgument("use_sim_time", default_value="false"),
            ExecuteProcess(
                cmd=[
                    "roboloc", "ros2", "--ros-args",
                    "--params-file", params_file,
                    "-r", ["__node:=", node_name],
                    "-p", ["use_sim_time:=", use_sim_time],
                ],
                output="screen",
            ),
        ]
    )
