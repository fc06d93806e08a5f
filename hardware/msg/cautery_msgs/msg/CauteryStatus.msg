# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# State reported by the electrosurgical unit.

std_msgs/Header header
bool enabled       # energy is being delivered
string mode        # "off" | "cut" | "coag"
string fault       # "" when healthy
