# Everything in the simulated box. Published latched on pack/scene/state after every change, with
# the stamp of the scene cloud it goes with; also the answer of the Reset service.

std_msgs/Header header       # stamp: that of the scene cloud; frame_id: box
SceneItem[] items
bool seeded                  # the scene was built from `seed` (false: seed means nothing)
int64 seed
string generation            # changes when the simulator restarts: the box is then not the one packed
string request_id            # the request this state answers ("" for any other change)
string error                 # why that request was refused (the box is then unchanged); "" when done
