# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# A check of the safety supervisor that failed (or a notable safety transition).

std_msgs/Header header
string kind        # the check, e.g. "joint_limit", "tool_speed", "state_timeout"
string message     # human-readable, names the offending quantity
float64 value      # offending value [SI unit of the check]
float64 bound      # the bound it violated [same unit]
string phase       # trial phase in which it happened
