# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# Log-only: every open-loop rollout one plan sampled, their learned returns, the chosen one and its truncation
# (topic /planner/rollouts). Arrays are flattened row-major and stored in the planner's own dtypes, so the
# log holds the decision bit for bit (replay compares against it).

std_msgs/Header header        # frame_id: the task frame; stamp: when the plan was made
string plan_id                # links /planner/rollouts, /planner/gate, /planner/summary and /planner/plan
uint64 seed                   # seed of the plan's noise
uint32 n_rollouts             # N
uint32 n_points               # T + 1 positions per rollout (row 0 is the start)
float32[] positions           # N*(T+1)*3 [m], task frame, index ((i*(T+1)) + t)*3 + axis
float32[] step_rewards        # N*(T+1) learned reward of each position (empty when not logged)
float64[] returns             # N normalised learned returns
uint32 chosen                 # argmax of returns
int32 truncation_index        # k: waypoints 0..k of the chosen rollout are executed; -1 when none
float64[] mean_deltas         # T: |m_t - m_(t-1)| of the chosen rollout [m]
float64[] std_deltas          # T: |s_t - s_(t-1)| of the chosen rollout [m]
string status                 # planner outcome: "planned" | "no_convergence" | "ood_refused"
