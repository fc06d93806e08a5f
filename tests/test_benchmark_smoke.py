"""The benchmarks run: a tiny run of each one CI does not otherwise exercise, so that a change elsewhere cannot
break them silently (the planner-latency script once did). Figures are not checked here (speed is measured
by running the benchmarks themselves), only that they run to the end and print their summary."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from tests.conftest import sim_cell_file

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str, timeout: float = 600.0) -> str:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, f"{script} exited {proc.returncode}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def test_planner_latency_runs_to_its_ratios() -> None:
    out = _run(
        "planner_latency.py", "--plans", "3", "--eager-plans", "1", "--torch-plans", "2", "--frames", "1",
        "--configs", "1", "2",
    )
    # config 2 rebuilds the sessions from the verified bytes (the path that once broke)
    assert "ratios from interleaved rounds" in out and "vs (a)" in out and "ours / floor" in out
    assert "unrolled graph vs per-step calls" in out
    deltas = [float(d) for d in re.findall(r"max \|Δpos\| ([0-9.e+-]+) m$", out, flags=re.M)]
    assert len(deltas) == 2 and max(deltas) < 1e-6  # both thread settings: the unrolled plan is the same plan


def test_executor_loop_runs_to_its_targets() -> None:
    out = _run("executor_loop.py", "--seconds", "3", "--inproc-seconds", "2", "--bare-calls", "200")
    # the wire loop against the mock process and the in-process loop (its loopback arm is an Arm too)
    assert "executor loop at 1000 Hz" in out and "targets:" in out and "in-process loop at 1000 Hz" in out
    assert "byte-identical on every call: True" in out
    # the loop ran on both compiled kernels, and the machine's own stalls were sampled beside it
    assert "compiled kernels: rate kernel yes; supervisor kernel True" in out
    assert "the arm link's codec: compiled (hardware._lbr_wire)" in out
    assert "independent sampler (own process" in out and "wake-ups later than 2 ms" in out
    # one witness per CPU, and the long periods matched against their stalls
    assert "witness: independent sampler" in out and "pinned to CPU 0" in out
    assert "steal time (the hypervisor ran other guests)" in out and "longest period with no witness stalled" in out
    assert "of which send (CDR encode + zenoh put)" in out


def test_executor_cycle_cost_runs_to_its_ratio() -> None:
    out = _run("executor_cycle_cost.py", "--cycles", "2000")
    assert "executor cycle cost: 2000 cycles" in out and "bare pinocchio FK+J+6x6 DLS" in out
    assert "ratio executor / bare:" in out and "target p99.9 <= 300 µs:" in out


def test_log_throughput_runs_through_its_three_parts() -> None:
    out = _run("log_throughput.py", "--n", "200", "--seconds", "0.2")
    assert "1. caller side of log()" in out and "2. sustained writer throughput" in out
    assert "Image 848x480 16UC1" in out and "3. a 200 Hz control-like loop" in out
    assert "200 Hz loop lateness, logging=False" in out and "200 Hz loop lateness, logging=True" in out


def test_mock_kuka_period_runs_with_a_command_stream() -> None:
    # the client process streams for max(seconds - 3, 1) s; its exit status is the benchmark's too
    # 8 s: the client (zenoh, the message types, the mock's imports) must find the mock commandable before the
    # mock ends; on a loaded 2-core machine its start-up alone took seconds
    out = _run("mock_kuka_period.py", "--seconds", "8", "--stream-hz", "100")
    assert "client: sent" in out and "deadline misses" in out and "commands               accepted" in out


def test_model_stack_cost_runs_both_thread_counts() -> None:
    out = _run("model_stack_cost.py", "--scale", "0.02")
    assert "intra_op_threads=1" in out and "intra_op_threads=2" in out
    assert out.count("planning pass (encode, decode, 30 x policy, reward)") == 2


def test_perception_cost_runs_every_setting_and_the_sampling() -> None:
    out = _run("perception_cost.py", "--frames", "2")
    for label in ("default (voxel 2 mm", "statistical outliers", "voxel 3 mm", "no voxel"):
        assert f"\n{label}" in out
    assert "new transform every frame" in out and "20000 -> 256:" in out


def test_planner_success_runs_to_its_rates() -> None:
    out = _run("planner_success.py", "--scenes", "1")
    assert "planning success (end point within 5 mm): " in out and "gate accept rate in distribution" in out
    assert "gate reject rate on perturbed scenes" in out and "missing_tissue" in out and "total " in out


def test_safety_check_cost_runs_to_the_stop() -> None:
    out = _run("safety_check_cost.py", "--n", "200")
    assert "check() RUNNING, reference path" in out and "check() STOPPING" in out
    assert "plan_joint_stop (ruckig," in out


def test_sim_scene_cost_runs_to_the_playback() -> None:
    out = _run("sim_scene_cost.py", "--scenes", "2", "--frames", "2")
    assert "generate_scene" in out and "VirtualD405.read, new scene each frame" in out
    assert "RealSenseCamera playback read" in out


def test_trial_success_runs_a_trial_and_its_replay(tmp_path: Path) -> None:
    out = _run(
        "trial_success.py", "--trials", "1", "--log-dir", str(tmp_path / "logs"), "--json", str(tmp_path / "t.json")
    )
    assert "seed 1000: " in out and "mock-cell trials: " in out and "replays reproduced bit for bit: " in out
    rows = json.loads((tmp_path / "t.json").read_text())
    assert rows["n"] == 1 and len(rows["trials"]) == 1 and list((tmp_path / "logs").glob("*.mcap"))


def test_trial_loop_runs_a_pair_and_leaves_the_fast_wire_out_of_one_log_only(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    # the watchdogs relaxed as in the trial tests (conftest.sim_cell_file): two whole trials on a shared 2-core CI
    # machine, where a 100 ms stall of either process is not what this smoke run is about (they have their own)
    cell = sim_cell_file(tmp_path, "tcp/127.0.0.1:7447")  # each trial replaces the endpoint with a free port
    out = _run(
        "trial_loop.py", "--pairs", "1", "--rate", "200", "--cell", str(cell), "--log-dir", str(tmp_path / "logs"),
        "--json", str(tmp_path / "t.json"),
    )
    assert "2 trials at 200 Hz" in out and "watchdogs: arm state 0.3 s, the mock's commands 0.5 s" in out
    assert "logged / unlogged" in out and "compute p99.9 [µs]" in out
    trials = json.loads((tmp_path / "t.json").read_text())["trials"]
    assert [t["variant"] for t in trials] == ["logged", "unlogged"]
    for t in trials:
        assert (t["state_timeout"], t["mock_command_timeout"]) == (0.3, 0.5), t
        assert t["outcome"] == "success" and t["loop"]["cycles"] > 0, t
        with open(t["log"], "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        counts = summary.statistics.channel_message_counts
        topics = {c.topic for cid, c in summary.channels.items() if counts.get(cid, 0) > 0}
        fast = {"/lbr/state", "/lbr/joint_states", "/lbr/command/joint_position"}
        # the baseline leaves exactly the 1 kHz streams out; the rest of the wire is logged in both
        assert fast <= topics if t["variant"] == "logged" else not fast & topics
        assert "/cautery/command" in topics and "/trial/events" in topics


def test_latent_probe_runs_to_its_probes() -> None:
    out = _run("latent_probe.py", "--fit-clouds", "60", "--scenes", "8", "--features", "100")
    assert "ridge (linear)" in out and "RBF features (100)" in out and "within 5 mm" in out


def test_long_periods_are_matched_against_the_witness_stalls_that_overlap_them() -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import executor_loop
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    np = executor_loop.np
    # periods ending at their wakes: 1 ms, then 3 ms over (10.000, 10.003], then 2.5 ms over (10.003, 10.0055]
    wakes = np.array([10.0, 10.003, 10.0055, 10.0065])
    periods = np.array([1e-3, 3e-3, 2.5e-3, 1e-3])
    stall = np.array([[10.0010, 10.0022]])  # inside the first long period only
    n, shared, own = executor_loop.long_periods_vs_stalls(wakes, periods, stall, 2e-3)
    assert (n, shared) == (2, 1) and own.tolist() == [2]
    # a stall that ends exactly where a period begins does not overlap it
    n, shared, own = executor_loop.long_periods_vs_stalls(wakes, periods, np.array([[9.9, 10.0]]), 2e-3)
    assert (n, shared) == (2, 0) and own.tolist() == [1, 2]
    n, shared, own = executor_loop.long_periods_vs_stalls(wakes, periods, np.zeros((0, 2)), 5e-3)
    assert (n, shared, own.size) == (0, 0, 0)
