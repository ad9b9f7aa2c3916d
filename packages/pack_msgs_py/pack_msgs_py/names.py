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
    "MARKERS_TOPIC",
    "PACK_ORDER_ACTION",
    "PACK_ITEM_RESULT_TOPIC",
    "PACK_RESULT_TOPIC",
    "PLACE_SERVICE",
    "PLACE_RESULT_TOPIC",
    "PREDICTION_TOPIC",
    "PRESENT_SERVICE",
    "REALSENSE_CLOUD_TOPIC",
    "RESET_SERVICE",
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
"""pack_interfaces/SceneState: ground truth of the simulated box, same stamp as its cloud; latched."""

HEATMAP_TOPIC = "pack/affordance/heatmap"
"""sensor_msgs/PointCloud2 with extra float32 ``affordance`` and ``yaw`` fields, for RViz."""

BEST_PLACEMENT_TOPIC = "pack/affordance/best_placement"
"""geometry_msgs/PoseStamped of the best placement (position + yaw) in BOX_FRAME; latched."""

TOP_K_TOPIC = "pack/affordance/top_k"
"""geometry_msgs/PoseArray of the k best placements, best first, in BOX_FRAME; latched."""

PREDICTION_TOPIC = "pack/affordance/prediction"
"""pack_interfaces/AffordancePrediction: top k with scores and the input clouds' stamps; latched."""

PLACE_RESULT_TOPIC = "pack/sim/place_result"
"""pack_interfaces/PlacementResult of every drop (also the Place service's answer), for observers."""

PACK_ITEM_RESULT_TOPIC = "pack/packer/item_result"
"""pack_interfaces/PackedItem: one item of an order placed (or failed)."""

PACK_RESULT_TOPIC = "pack/packer/result"
"""pack_interfaces/OrderResult: the packer's summary of a whole order; latched."""

MARKERS_TOPIC = "pack/packer/markers"
"""visualization_msgs/MarkerArray of the box as the packer knows it (walls, the items it recorded,
the current item's candidates), for RViz and Foxglove; each array replaces the last; latched."""

# --- services and actions -----------------------------------------------------------------

PRESENT_SERVICE = "pack/sim/present"
"""pack_interfaces/srv/Present: present this item next (its cloud is published on ITEM_CLOUD_TOPIC)."""

PLACE_SERVICE = "pack/sim/place"
"""pack_interfaces/srv/Place: drop an item at (x, y, yaw) and answer with what the drop did."""

RESET_SERVICE = "pack/sim/reset"
"""pack_interfaces/srv/Reset: rebuild the box (the default request empties it)."""

PACK_ORDER_ACTION = "pack/packer/pack_order"
"""pack_interfaces/action/PackOrder: pack an order, one feedback per item, cancel between items."""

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
