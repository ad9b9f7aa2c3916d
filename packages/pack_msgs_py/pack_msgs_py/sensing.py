"""What the cell senses, by default: the size of its clouds and the camera's mount.

Written once here, in the contract, because every side of it uses them: the simulator renders and
samples clouds of this size from a camera at this height (pack_sim), the camera node resamples a
real camera's cloud to it and assumes that mount until told its pose (pack_perception), the model
scores clouds of this size and its training augments depth noise for that camera (pack_affordance).
"""

from __future__ import annotations

SCENE_POINTS = 10_000
"""Points in a scene cloud (the partial cloud of the box, seen from above)."""
ITEM_POINTS = 10_000
"""Points in an item cloud (the complete cloud of the item to place)."""
CAMERA_HEIGHT = 0.75
"""m from the box's inner floor up to the camera, which looks straight down at the floor centre."""
