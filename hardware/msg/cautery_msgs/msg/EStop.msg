# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# Emergency stop: every receiver switches the cautery off, stops the arm and holds.

std_msgs/Header header
string source      # who raised it (operator, supervisor, watchdog, ...)
string reason
