# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# Ground truth of the mock cell, given to the mock electrosurgical unit (never to the runtime's planner).

std_msgs/Header header
geometry_msgs/Point attachment_base  # attachment point in the base frame (link_0) [m]
geometry_msgs/Pose flange_tcp        # cautery tip in the flange frame (link_ee) [m]
float64 cut_radius                   # [m] the energised tip must stay within this distance
float64 cut_dwell                    # [s] for this long (cumulative within one energised burst)
uint32 seed                          # scene seed
