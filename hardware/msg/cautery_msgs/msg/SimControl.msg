# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# Control of the mock cell.

std_msgs/Header header
string action      # "rearm" | "home" | "fault"
