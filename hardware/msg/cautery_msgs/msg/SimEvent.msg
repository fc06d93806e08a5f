# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# Something the mock cell did (command rejected, watchdog, cut registered, ...).

std_msgs/Header header
string kind
string detail
float64 value
