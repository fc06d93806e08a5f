# Joint position command of a KUKA LBR through the Fast Robot Interface (FRI).
# Source: lbr_fri_idl (github.com/lbr-stack/lbr_fri_idl, also vendored in lbr-stack/lbr_fri_ros2_stack 2.x),
# file msg/LBRJointPositionCommand.msg. Field layout reproduced for wire compatibility; comments are ours.
# Topic: <ns>/command/joint_position (zenoh key of the same name through zenoh-bridge-ros2dds).

float64[7] joint_position  # [rad], joints A1..A7
