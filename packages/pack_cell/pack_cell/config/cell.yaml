# The packing cell's one configuration: the box, the thesis order, the launch arguments and each
# node's fixed parameters. Both bring-ups read it: `pack_cell` (a venv, no ros2 launch) and
# `ros2 launch pack_cell pack_cell.launch.py`. Each launch argument is also a pack_cell option
# (scene_source -> --scene-source). To change the cell, copy this file, edit it, and pass it with
# `pack_cell --config FILE` or `ros2 launch pack_cell pack_cell.launch.py config:=FILE`.

# The carton (m; box frame: origin at the inner floor centre, z up). Every node gets it as its
# box.* parameters. Keys: inner_x, inner_y, inner_z, wall, floor (m) and color (rgb 0..1); a key
# left out keeps the default carton's value (pack_msgs_py.box.BoxSpec; docs/cell.md lists them).
box: {}

# Thesis section 3.6: the 7-item order of the list experiment and of `make demo`.
thesis_order: &thesis_order [sugar_box, apple, bleach_cleanser, pudding_box, chips_can, peach, orange]

arguments:
  scene_source:
    default: sim
    choices: [sim, bag, realsense_bag, topic]
    description: >-
      Where the scene cloud comes from: sim (the simulator renders it), bag (a ROS 2 bag of
      PointCloud2), realsense_bag (a RealSense .bag recording), topic (a live driver cloud).
  order:
    default: *thesis_order
    description: Items to pack once at start-up; [] = wait for PackOrder goals (pack_order).
  order_id:
    default: thesis_order
    description: Name of the start-up order (its report subfolder).
  report_dir:
    default: pack_reports
    description: Folder for the order reports (one subfolder per order).
  checkpoint:
    default: developed
    description: Affordance model, developed, baseline or a checkpoint path.
  device:
    default: cpu
    description: Torch device of the affordance node (cpu, cuda).
  seed:
    default: 0
    description: Seed of the reset scene and of the cloud sampling.
  scene_items:
    default: []
    description: Items in the box before the order (the simulator builds that scene).
  retries:
    # default: the packer node's (pack_cell.placement_loop.RETRIES)
    description: Further top-k candidates tried after an unstable drop.
  bag_path:
    default: ""
    description: The recording, for scene_source bag or realsense_bag.
  camera_topic:
    default: /camera/camera/depth/color/points
    description: The driver's cloud topic, for scene_source topic.
  catalogue:
    default: ""
    description: >-
      YAML file of your own items from meshes, with their labels (see docs/packing_world.md);
      empty = the built-in catalogue.
  ycb_root:
    default: ""
    description: Folder with real YCB models (NNN_name/google_16k/textured.obj); empty = generated meshes.
  namespace:
    default: ""
    description: >-
      ROS namespace of every node of this cell (e.g. cell_a); cells in different namespaces share
      a ROS domain without cross-talk. Empty = the root namespace.
  record:
    default: false
    description: >-
      Record the cell's topics into a ROS 2 bag (MCAP) beside the report, for Foxglove and
      `ros2 bag play`: <report_dir>/recordings/<order_id> (recorder_node).
  view_recording:
    default: false
    description: >-
      Write each order as a Rerun recording, <report_dir>/<order_id>/cell.rrd: the 3D view without
      ROS (`rerun cell.rrd` opens it; pack_cell.cell_view).

# Parameters per node that differ from the node's own defaults (docs/cell.md lists every node's
# parameters and defaults); the launch arguments above set the ones they name. The scoring settings
# given to affordance_node here (k, yaws_deg, min_distance, item_points, keep_inside_walls,
# wall_margin) are the ones the evaluation and the in-process cell use too.
nodes:
  sim_node: {}
  affordance_node: {}
  packer_node: {}
  camera_node: {}
  recorder_node: {}
