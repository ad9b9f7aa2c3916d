# One scored placement: a scene point and the turn of the item that scored best there.

geometry_msgs/Point position  # the scene point, box frame (m)
float64 yaw                   # the item's turn about z (rad)
float64 score                 # the network's affordance score, 0 (bad) to 1 (good)
