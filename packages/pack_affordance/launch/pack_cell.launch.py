"""The packing cell: sim_node, affordance_node and packer_node (+ camera_node for real clouds).

    ros2 launch pack_affordance pack_cell.launch.py
    ros2 launch pack_affordance pack_cell.launch.py order:="[apple, lemon]" checkpoint:=baseline
    ros2 launch pack_affordance pack_cell.launch.py scene_source:=bag bag_path:=/data/box_bag
    ros2 launch pack_affordance pack_cell.launch.py scene_source:=realsense_bag bag_path:=/data/box.bag
    ros2 launch pack_affordance pack_cell.launch.py scene_source:=topic \
        camera_topic:=/camera/camera/depth/color/points order:="[]"

scene_source:=sim    the simulator renders the scene cloud (default)
scene_source:=bag    camera_node replays a ROS 2 bag of PointCloud2 as the scene cloud
scene_source:=realsense_bag  camera_node replays a librealsense .bag recording (depth + colour)
scene_source:=topic  camera_node conditions a live driver cloud (e.g. realsense2_camera)
With a camera source, sim_node still presents items and executes placements, but its own scene cloud
is moved to /pack/sim/scene_cloud, so the affordance node sees only the camera's.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import EqualsSubstitution, LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

THESIS_ORDER = "[sugar_box, apple, bleach_cleanser, pudding_box, chips_can, peach, orange]"


def generate_launch_description() -> LaunchDescription:
    arg = LaunchConfiguration
    from_sim = EqualsSubstitution(arg("scene_source"), "sim")
    arguments = [
        DeclareLaunchArgument(
            "scene_source",
            default_value="sim",
            choices=["sim", "bag", "topic"],
            description="scene cloud source",
        ),
        DeclareLaunchArgument(
            "order", default_value=THESIS_ORDER, description="items to pack; [] = wait for orders"
        ),
        DeclareLaunchArgument("order_id", default_value="thesis_order", description="report subfolder"),
        DeclareLaunchArgument("report_dir", default_value="pack_reports", description="report folder"),
        DeclareLaunchArgument(
            "checkpoint", default_value="developed", description="developed, baseline or a path"
        ),
        DeclareLaunchArgument("device", default_value="cpu", description="torch device"),
        DeclareLaunchArgument("seed", default_value="0", description="scene and sampling seed"),
        DeclareLaunchArgument("scene_items", default_value="[]", description="items in the box at start"),
        DeclareLaunchArgument("bag_path", default_value="", description="recording (bag, realsense_bag)"),
        DeclareLaunchArgument(
            "camera_topic",
            default_value="/camera/camera/depth/color/points",
            description="driver cloud (scene_source:=topic)",
        ),
    ]
    sim_parameters = [{"seed": arg("seed"), "scene_items": arg("scene_items")}]
    sim = Node(
        package="pack_sim",
        executable="sim_node",
        name="sim_node",
        parameters=sim_parameters,
        condition=IfCondition(from_sim),
        output="screen",
    )
    sim_beside_camera = Node(
        package="pack_sim",
        executable="sim_node",
        name="sim_node",
        parameters=sim_parameters,
        remappings=[("/pack/scene/cloud", "/pack/sim/scene_cloud")],
        condition=UnlessCondition(from_sim),
        output="screen",
    )
    camera_bag = Node(
        package="pack_perception",
        executable="camera_node",
        name="camera_node",
        parameters=[{"source": arg("scene_source"), "bag_path": arg("bag_path"), "seed": arg("seed")}],
        condition=IfCondition(PythonExpression(["'", arg("scene_source"), "' in ('bag', 'realsense_bag')"])),
        output="screen",
    )
    camera_live = Node(
        package="pack_perception",
        executable="camera_node",
        name="camera_node",
        parameters=[{"source": "topic", "input_topic": arg("camera_topic"), "seed": arg("seed")}],
        condition=IfCondition(EqualsSubstitution(arg("scene_source"), "topic")),
        output="screen",
    )
    affordance = Node(
        package="pack_affordance",
        executable="affordance_node",
        name="affordance_node",
        parameters=[
            {
                "checkpoint": arg("checkpoint"),
                "device": arg("device"),
                "seed": arg("seed"),
                # A camera streams scene clouds newer than the item: pair them anyway.
                "item_must_follow_scene": from_sim,
            }
        ],
        output="screen",
    )
    packer = Node(
        package="pack_affordance",
        executable="packer_node",
        name="packer_node",
        parameters=[
            {
                "order": arg("order"),
                "order_id": arg("order_id"),
                "report_dir": arg("report_dir"),
                "reset_seed": arg("seed"),
                "reset_items": arg("scene_items"),
            }
        ],
        output="screen",
    )
    return LaunchDescription(
        arguments + [sim, sim_beside_camera, camera_bag, camera_live, affordance, packer]
    )
