"""Start the light3dpose node with config/node.yaml (and optionally rviz2 with our view).

    ros2 launch light3dpose light3dpose.launch.py calibration:=/path/rig.yaml
    ros2 launch light3dpose light3dpose.launch.py calibration:=rig.yaml device:=cuda rviz:=true
    ros2 launch light3dpose light3dpose.launch.py params_file:=my_node.yaml

Arguments left empty keep the value of the params file; the node's own defaults are the same
values as config/node.yaml. Needs a full ROS 2 install (the `launch` and `launch_ros` packages).
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = "light3dpose"
NODE_NAME = "light3dpose"  # outputs: /light3dpose/markers, /light3dpose/poses
OVERRIDES = ("calibration", "device", "model")  # passed to the node only when not empty
TRUE = ("true", "1", "yes", "on")


def _actions(context, share: str) -> list:
    """The node (params file + non-empty overrides) and, with rviz:=true, rviz2."""
    params: list = [LaunchConfiguration("params_file").perform(context)]
    overrides = {key: LaunchConfiguration(key).perform(context) for key in OVERRIDES}
    overrides = {key: value for key, value in overrides.items() if value}
    if overrides:
        params.append(overrides)
    actions = [
        Node(
            package=PACKAGE,
            executable="node",
            name=NODE_NAME,
            parameters=params,
            output="screen",
            emulate_tty=True,
        )
    ]
    if LaunchConfiguration("rviz").perform(context).lower() in TRUE:
        rviz_config = os.path.join(share, "config", "light3dpose.rviz")
        actions.append(
            Node(
                package="rviz2",
                executable="rviz2",
                name="rviz2",
                arguments=["-d", rviz_config],
                output="screen",
            )
        )
    return actions


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "params_file",
                default_value=os.path.join(share, "config", "node.yaml"),
                description="node parameters (ros__parameters under light3dpose)",
            ),
            DeclareLaunchArgument(
                "calibration", default_value="", description="calibration file; empty = the params file's"
            ),
            DeclareLaunchArgument(
                "device", default_value="", description="cpu, cuda, cuda:1, ...; empty = the params file's"
            ),
            DeclareLaunchArgument(
                "model", default_value="", description="volumetric checkpoint; empty = the params file's"
            ),
            DeclareLaunchArgument(
                "rviz", default_value="false", description="also start rviz2 with config/light3dpose.rviz"
            ),
            OpaqueFunction(function=_actions, kwargs={"share": share}),
        ]
    )
