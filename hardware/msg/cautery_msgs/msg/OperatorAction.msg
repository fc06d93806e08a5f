# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# An operator input (confirm, abort, ...).

std_msgs/Header header
string action
string detail
