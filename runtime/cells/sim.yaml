# The built-in mock cell: every piece of hardware is replaced by sim_mock/, speaking the same wire.
# Frames: the task frame is the one the models were trained in (FACTS §2: start [0, -0.3, 0.05],
# box x [-0.1, 0.1], y [-0.45, -0.35], z [0.03, 0.1]); the sim cell's calibration puts it in front of the arm.
name: sim
kind: sim
robot:
  model: med7
  namespace: lbr
  home_joints: [0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0]   # tip at task start, pointing down
  tool:
    tcp_xyz: [0.0, 0.0, 0.15]
    tcp_rpy: [0.0, 0.0, 0.0]
camera:
  serial: "sim-d405"
  # width x height at fps: one of the D405's depth modes (hardware/d405_modes.py); any other is refused
  width: 848
  height: 480
  fps: 30
zenoh:
  mode: peer
  connect: ["tcp/127.0.0.1:7447"]
  listen: []
  multicast_scouting: false
control:
  rate_hz: 200
  # the control thread on the highest CPU, the spawned mock KUKA on the others (their caches apart); a real
  # cell names its control PC's CPU (an isolcpus one) or leaves it to the kernel (null, the default)
  cpu: last
safety:
  # The mock cell runs on a laptop beside everything else (2 shared cores in CI): the arm-state watchdog is
  # relaxed from the 0.05 s default to 0.1 s here only. A real cell keeps the default.
  state_timeout: 0.1
log:
  dir: logs
  min_free_mb: 100
sim:
  seed: 0
  tissue_size: [0.20, 0.20]
  stiffness: 1.0
  lift_height: 0.06
  camera_noise: 0.0005
  # the mock KUKA's command watchdog: no setpoint for this long → it holds and leaves commanding (as FRI does)
  mock_command_timeout: 0.1
