# What the affordance node concluded from one (scene, item) cloud pair, best candidate first.
# The stamps name the input clouds: a consumer tells a prediction for the current scene and item
# from one computed on an older pair.

std_msgs/Header header                 # stamp: the scene cloud's; frame_id: the candidates' (box)
builtin_interfaces/Time item_stamp     # the item cloud's stamp
PlacementCandidate[] candidates        # best first; at least one
uint32 scene_points                    # points of the scene cloud the network read
uint32 item_points                     # points of the item cloud
string checkpoint                      # the model that scored them
float64 seconds                        # the network's time on the pair
