# What a drop did: where the item came to rest and whether that is acceptable.

string request_id            # the request this answers
string item
float64 x                    # commanded position (box frame, m) and turn (rad)
float64 y
float64 yaw
bool stable                  # at rest, little drift and turn, inside the box
bool at_rest
bool inside_box
bool start_penetration       # it started inside something
geometry_msgs/Pose final_pose  # where it came to rest (box frame)
float64 drift_xy             # xy distance from the commanded position (m)
float64 rotation_change_deg
string support               # what carries most of its weight: "floor" or an item instance
string error                 # why the command could not run ("" when it ran)
bool kept                    # the item stays in the box (false: taken out again, or an error)
float64 physics_s            # wall time of the drop and settling
float64 render_s             # wall time of rendering the new scene cloud (0 if the box did not change)
string outside               # why it came to rest outside the box ("" when inside)
string[] supports            # every partner carrying part of its weight, most first
string[] touching            # every partner it touches at rest
