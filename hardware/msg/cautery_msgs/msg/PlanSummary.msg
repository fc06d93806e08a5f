# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# Log-only: what one plan decided and what it was made from, as shown to the operator (topic /planner/summary).

std_msgs/Header header                  # frame_id: the task frame; stamp: when the plan was made
string plan_id
string status                           # "planned" | "no_convergence" | "ood_refused"
uint64 seed
uint32 n_rollouts                       # N
uint32 horizon                          # T
uint32 chosen                           # index of the chosen rollout
int32 truncation_index                  # k, -1 when not planned
float64 predicted_return                # normalised learned return of the chosen rollout
bool has_end_point                      # false when not planned (end_point is then all zero)
geometry_msgs/Point end_point           # [m] task frame: position k, the estimated attachment point
float64 distance_from_tool              # [m] from the tool tip to end_point; NaN when unknown
builtin_interfaces/Time input_stamp     # header stamp of the cloud (and depth frame) the plan was made from
string[] model_roles                    # e.g. "encoder", "decoder", "reward", "policy"
string[] model_sha256                   # sha256 of each role's file, same order
string settings_json                    # the planner settings, JSON
float64 planning_time                   # [s] wall time of the whole plan
