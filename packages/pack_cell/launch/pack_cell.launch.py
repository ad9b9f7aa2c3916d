"""The packing cell: sim_node, affordance_node and packer_node (+ camera_node for real clouds).

    ros2 launch pack_cell pack_cell.launch.py
    ros2 launch pack_cell pack_cell.launch.py order:="[apple, lemon]" checkpoint:=baseline
    ros2 launch pack_cell pack_cell.launch.py scene_source:=bag bag_path:=/data/box_bag
    ros2 launch pack_cell pack_cell.launch.py scene_source:=realsense_bag bag_path:=/data/box.bag
    ros2 launch pack_cell pack_cell.launch.py scene_source:=topic \
        camera_topic:=/camera/camera/depth/color/points order:="[]"
    ros2 launch pack_cell pack_cell.launch.py config:=/path/to/my_cell.yaml

The launch arguments, their defaults and choices, the box and the fixed node parameters come from
the cell config (pack_cell/config/cell.yaml, or ``config:=FILE``); which nodes start with which
parameters is ``pack_cell.launch_plan.cell_nodes``, the plan the venv bring-up ``pack_cell`` runs
too. This file only turns that plan into launch actions.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from pack_cell.config import default_config_path, load_cell_config
from pack_cell.launch_plan import cell_nodes


def _default_text(value) -> str:
    return "[" + ", ".join(value) + "]" if isinstance(value, list) else str(value)


def _nodes(context, *args, **kwargs):
    """The plan for the arguments as given (evaluated at launch time, when their values are known).

    An argument left at the shipped config's default takes the default of ``config:=FILE``."""
    shipped = load_cell_config()
    config = load_cell_config(LaunchConfiguration("config").perform(context))
    values = {}
    for name in config.arguments:
        given = LaunchConfiguration(name).perform(context) if name in shipped.arguments else None
        if given is not None and given != _default_text(shipped.arguments[name].default):
            values[name] = given
    return [
        Node(
            package=n.package,
            executable=n.executable,
            name=n.name,
            parameters=[n.parameters],
            remappings=list(n.remappings),
            namespace=n.namespace,
            output="screen",
        )
        for n in cell_nodes(config, values)
    ]


def generate_launch_description() -> LaunchDescription:
    config = load_cell_config()
    arguments = [
        DeclareLaunchArgument(
            "config", default_value=str(default_config_path()), description="cell config file"
        )
    ]
    for a in config.arguments.values():
        kwargs = {"choices": list(a.choices)} if a.choices else {}
        arguments.append(
            DeclareLaunchArgument(
                a.name, default_value=_default_text(a.default), description=a.description, **kwargs
            )
        )
    return LaunchDescription(arguments + [OpaqueFunction(function=_nodes)])
