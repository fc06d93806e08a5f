# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# A transition of the trial state machine.

std_msgs/Header header
string trial_id
string state
string detail
