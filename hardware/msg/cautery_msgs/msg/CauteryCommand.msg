# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# Request to the electrosurgical unit; the sender repeats it as a keep-alive (the unit switches off when
# commands stop arriving).

std_msgs/Header header
bool enable        # true: energise the electrode
string mode        # "off" | "cut" | "coag"
uint32 seq         # increasing per sender
