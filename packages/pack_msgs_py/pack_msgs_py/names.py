"""Topic and frame names shared by every node of the packing cell.

One place for the strings, so a renamed topic cannot silently split the graph into
publishers and subscribers that never meet. Nodes should still expose their topics as
remappable (launch ``remappings``); these are the defaults.

The cell's names are relative: each node resolves them in its own namespace, so a cell started
in namespace ``/cell_a`` (``-r __ns:=/cell_a``, ``pack_cell --namespace cell_a``, the launch
file's ``namespace`` argument) talks on ``/cell_a/pack/...`` and two cells share a ROS domain
without cross-talk. In the root namespace they resolve to ``/pack/...``. The camera driver's
topic stays absolute: a driver runs outside the cell's namespace.
"""

from __future__ import annotations

__all__ = [
    "BEST_PLACEMENT_TOPIC",
    "BOX_FRAME",
    "CAMERA_OPTICAL_FRAME",
    "HEATMAP_TOPIC",
    "ITEM_CLOUD_TOPIC",
    "ITEM_FRAME",
    "ORDER_TOPIC",
    "PACK_ITEM_RESULT_TOPIC",
    "PACK_RESULT_TOPIC",
    "PLACE_COMMAND_TOPIC",
    "PLACE_RESULT_TOPIC",
    "PREDICTION_TOPIC",
    "PRESENT_TOPIC",
    "REALSENSE_CLOUD_TOPIC",
    "RESET_TOPIC",
    "SCENE_CLOUD_TOPIC",
    "SCENE_STATE_TOPIC",
    "TOP_K_TOPIC",
    "WORLD_FRAME",
]

# --- topics -------------------------------------------------------------------------------

SCENE_CLOUD_TOPIC = "pack/scene/cloud"
"""sensor_msgs/PointCloud2 of the box contents (xyz + rgb) in BOX_FRAME; latched."""

ITEM_CLOUD_TOPIC = "pack/item/cloud"
"""sensor_msgs/PointCloud2 of the item to be placed next, in ITEM_FRAME; latched."""

SCENE_STATE_TOPIC = "pack/scene/state"
"""std_msgs/String with a ``SceneState`` JSON payload: ground truth of the simulated box."""

HEATMAP_TOPIC = "pack/affordance/heatmap"
"""sensor_msgs/PointCloud2 with an extra float32 ``affordance`` field, for RViz (Intensity)."""

BEST_PLACEMENT_TOPIC = "pack/affordance/best_placement"
"""geometry_msgs/PoseStamped of the best placement (position + yaw) in BOX_FRAME; latched."""

TOP_K_TOPIC = "pack/affordance/top_k"
"""geometry_msgs/PoseArray of the k best placements, best first, in BOX_FRAME; latched."""

PREDICTION_TOPIC = "pack/affordance/prediction"
"""std_msgs/String with an ``AffordancePrediction`` JSON payload: top k with scores and input stamps."""

PLACE_COMMAND_TOPIC = "pack/sim/place"
"""std_msgs/String with a ``PlacementCommand`` JSON payload: asks the simulator to drop an item."""

PLACE_RESULT_TOPIC = "pack/sim/place_result"
"""std_msgs/String with a ``PlacementResult`` JSON payload: what the simulated drop did."""

PRESENT_TOPIC = "pack/sim/present"
"""std_msgs/String with an ``ItemRequest`` JSON payload: present this item next (its cloud follows)."""

RESET_TOPIC = "pack/sim/reset"
"""std_msgs/String: empty text empties the box; a ``ResetRequest`` JSON payload builds a given scene."""

ORDER_TOPIC = "pack/packer/order"
"""std_msgs/String with an ``Order`` JSON payload: the grocery items to pack."""

PACK_ITEM_RESULT_TOPIC = "pack/packer/item_result"
"""std_msgs/String with a ``PackedItem`` JSON payload: one item of an order placed (or failed)."""

PACK_RESULT_TOPIC = "pack/packer/result"
"""std_msgs/String with an ``OrderResult`` JSON payload: the packer's summary of a whole order."""

REALSENSE_CLOUD_TOPIC = "/camera/camera/depth/color/points"
"""Default cloud of realsense2_camera (node /camera/camera); older wrappers drop one ``camera``."""

# --- frames -------------------------------------------------------------------------------

BOX_FRAME = "box"
"""Carton frame: origin at the centre of the inner floor, z up, x and y along the walls."""

CAMERA_OPTICAL_FRAME = "camera_color_optical_frame"
"""Optical frame of the colour camera (x right, y down, z forward)."""

ITEM_FRAME = "item"
"""The acting item's own frame: origin at the centre of its bottom face, z up, resting pose."""

WORLD_FRAME = "world"
"""Fixed root frame of the cell; the box and the camera are placed relative to it."""
