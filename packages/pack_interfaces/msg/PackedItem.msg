# One item of an order as the packer placed it and judged it (MS, MD: thesis eq. 3.1-3.2).

# ms_lt_md and twin_accepted: three values
int8 UNKNOWN=-1              # not applicable (no item of that class in the box; verification off)
int8 NO=0
int8 YES=1
# chosen_from ("" when verification was off: an empty constant would trip bag readers)
string FROM_NETWORK="network" # one of the network's candidates
string FROM_RULE="rule"        # one of the twin's own places

string order_id
uint32 index                 # position in the order, from 0
string item                  # catalogue name
bool hard
bool placed                  # false: it could not be placed (error says why)
geometry_msgs/Point position # the executed candidate (box frame, m)
float64 yaw
float64 score                # its network score
uint32 attempts              # drops tried
bool stable
float64 ms                   # mean distance to same-class items (m); NaN: n.a.
float64 md                   # mean distance to other-class items (m); NaN: n.a.
int8 ms_lt_md                # MS < MD: YES, NO or UNKNOWN
bool plausible               # the plausibility rule accepts where it rests
string clause                # the rule's deciding clause
geometry_msgs/Point final_position  # where it came to rest
float64 present_s            # request to prediction, less the network's time
float64 predict_s            # the network's time
float64 place_s              # drops and settling, all attempts
float64 sense_s              # rendering the scene cloud after it
float64 total_s              # request to result, all waits
string error
uint32 checked               # candidates the twin checked before the drop (0: verification off)
uint32 chosen_rank           # the executed one's rank among those checked (0: verification off)
uint32 rule_checked          # of checked, the twin's own places
string chosen_from           # FROM_NETWORK, FROM_RULE, or "" (verification off)
int8 twin_accepted           # the twin accepted the executed candidate: YES, NO or UNKNOWN
string twin_clause           # the twin's deciding clause for it
float64 verify_s             # building the twin and checking, before the drop
float64 twin_build_s         # of verify_s, building the twin
