# State of a KUKA LBR as exposed by the Fast Robot Interface (FRI), mirroring KUKA::FRI::LBRState.
# Source: lbr_fri_idl (github.com/lbr-stack/lbr_fri_idl, also vendored in lbr-stack/lbr_fri_ros2_stack 2.x),
# file msg/LBRState.msg, as it is for FRI >= 2 (the current definition: no commanded_joint_position, which only
# the FRI 1.x build, the fri-1 branch, carries). Field order and types reproduced for wire compatibility;
# comments are ours.
# Topic: <ns>/state. Integer fields carry the FRI enum values (e.g. session_state: 0 IDLE, 1 MONITORING_WAIT,
# 2 MONITORING_READY, 3 COMMANDING_WAIT, 4 COMMANDING_ACTIVE; connection_quality: 0 POOR .. 3 EXCELLENT).

float64 sample_time                   # [s] FRI send period
int8 session_state
int8 connection_quality
int8 safety_state
int8 operation_mode
int8 drive_state
int8 client_command_mode
int8 overlay_type
int8 control_mode
uint32 time_stamp_sec                 # [s] controller time
uint32 time_stamp_nano_sec            # [ns]
float64[7] measured_joint_position    # [rad]
float64[7] measured_torque            # [N m]
float64[7] commanded_torque           # [N m]
float64[7] external_torque            # [N m]
float64[7] ipo_joint_position         # [rad] the commanded position as the robot interpolates it
float64 tracking_performance          # [-] in [0, 1]
