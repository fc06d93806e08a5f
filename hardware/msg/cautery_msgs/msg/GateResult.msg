# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# Log-only: the out-of-distribution gate's verdict on the cloud of one plan (topic /planner/gate).

std_msgs/Header header
string plan_id
float64 score                 # [m^2] Chamfer distance of the cloud to its reconstruction; NaN if a model misbehaved
float64 threshold             # [m^2] the manifest's ood.threshold
bool accepted                 # score <= threshold
string mode                   # "enforce" | "off" (only recorded)
bool refuses                  # enforced and not accepted: the plan is refused
