# A starting point for a REAL cell (the KUKA LBR Med through lbr_fri_ros2_stack + zenoh-bridge-ros2dds on this
# machine, a RealSense D405, the electrosurgical unit's adapter on zenoh). Copy it, rename the cell, and fill in
# every line marked FILL IN; `cautery plan --cell FILE` then reports what is still missing (no motion).
# Every field and its bounds: runtime/cell_config.py. Keys not listed take the defaults shown there — the
# safety section's defaults are a real cell's (the sim cell relaxes only its arm-state watchdog).
name: or-cell-1                        # FILL IN: names its calibration and logs (a calibration of another cell is refused)
kind: real
robot:
  model: med7                          # med7 or med14
  namespace: lbr                       # lbr_fri_ros2_stack's robot namespace (its topics: <ns>/command/joint_position, <ns>/state)
  home_joints: [0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0]   # FILL IN: the tip at the stack's start, pointing down
  tool:
    tcp_xyz: [0.0, 0.0, 0.15]          # nominal tip [m] in the flange frame; the calibration's pivot replaces it
    tcp_rpy: [0.0, 0.0, 0.0]
camera:
  serial: ""                           # FILL IN: the D405's serial (empty: the only D405 attached)
  width: 848                           # one of the D405's depth modes (hardware/d405_modes.py)
  height: 480
  fps: 30
zenoh:
  mode: peer
  # the bridge on this machine: plain tcp on loopback is allowed; any endpoint off this machine needs
  # mutual TLS (tls: enabled, root_ca, cert, key, and tls/… endpoints) — a real cell refuses it otherwise
  connect: ["tcp/127.0.0.1:7447"]
  listen: []
  multicast_scouting: false
calibration:
  file: or-cell-1-calibration.json     # FILL IN: written by the calibration steps (cautery calibrate …); required
  max_age_days: 30
control:
  rate_hz: 200                         # lbr_fri_ros2_stack's controller rate; the loop holds up to 1 kHz
  cpu: null                            # or the control PC's isolated CPU (e.g. an isolcpus one)
log:
  dir: logs
  min_free_mb: 100
models:
  stack: null                          # null: the shipped stack; its OOD gate must be calibrated (models verify says)
