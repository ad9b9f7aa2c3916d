# One item in the simulated box as the simulator knows it (ground truth). Only the evaluation and
# data generation judge by it; the packer works from camera clouds and its own record.

string name                  # catalogue name, e.g. "apple"
string instance              # unique in the scene, e.g. "apple_0"
bool hard                    # a hard grocery (false: soft)
bool stackable               # other items may rest on it
geometry_msgs/Pose pose      # in the box frame: position of the item's frame origin, orientation
geometry_msgs/Vector3 size   # extents along the item's own axes (m)
