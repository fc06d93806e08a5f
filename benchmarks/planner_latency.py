"""Capture → decision latency of the planner, against PyTorch references and the FLOP floor, in one run.

Capture = perception (``runtime.perception``) of a virtual-D405 depth frame of a mock-cell scene (frames
rendered and read through ``rs.software_device`` before timing; a plain ray-cast frame if librealsense is
unavailable); decision = ``Planner.plan`` (encode, OOD gate, 200 × 30 rollouts, one reward call, argmax,
convergence) on a random-weight stack exported by ``models.export`` (weights do not change the cost).

Printed in the same run:
  (a) a PyTorch eager reference doing the computation the way the authors' ``RL_policy/example_code.py``
      does it — rollout by rollout, step by step: ``cat(eef, latent)`` → actor → ``MultivariateNormal``
      → ``sigmoid_clip`` per axis, then one layer-for-layer reward call per rollout on its 31 points;
  (b) a batched PyTorch version of the same networks, layer for layer (the latent concatenated to every
      row), all rollouts of a step in one call and one reward call;
  (b') batched PyTorch with our export graphs (the latent's share of the first layers computed once);
  (c) the FLOP count of our planning computation / this machine's measured fp32 matmul throughput
      (numpy 6000×256 @ 256×128, measured several times during the run) = the FLOP floor.
All references use the same standard normals as the planner and are checked to choose the same rollout.
Figures are wall time on a shared 2-core machine: noisy; compare ratios measured in the same run.

Also printed: the rollout stage with the load-time unrolled rollout graph (``runtime.planner.rollout_graph``:
one onnxruntime call per block of rollouts) vs T per-step policy calls, interleaved, per thread setting; and
the policy call through the stack's verified session vs the planner's load-time rewritten one
(``runtime.planner.activation_rewrite``: Selu → vectorised elementwise nodes), interleaved, 1 thread.

Run: .venv/bin/python benchmarks/planner_latency.py [--plans 200] [--configs 1 2spin 2] [--profile]
"""

from __future__ import annotations

import argparse
import functools
import gc
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F

from hardware.camera import DepthFrame
from models.defaults import paper_stack_spec
from models.export import StackNetworks, export_stack
from models.manifest import Manifest, NoiseConvention, StackRole
from models.stack import ModelStack, load_stack
from runtime.perception import Perception, PerceptionSettings
from runtime.planner import OrtFastPath, Planner, PlannerSettings, draw_noise
from runtime.planner.activation_rewrite import rewrite_exp_activations

MATMUL = (6000, 256, 128)
ROUND_BURST = 5
"""Back-to-back calls per measurement in each interleaved round (their median is the round's figure)."""


# --------------------------------------------------------------------------------------------- the frames


def capture_frames(n: int) -> tuple[list[DepthFrame], npt.NDArray[np.float64], str]:
    """``n`` depth frames of mock-cell scenes (seeds 0..n−1) and T_task_camera (4, 4)."""
    from sim_mock.cell_geometry import NOMINAL_INTRINSICS, NOMINAL_T_TASK_CAMERA
    from sim_mock.scene import generate_scene
    from sim_mock.scene_params import SceneParams

    scenes = [generate_scene(SceneParams(seed=s)) for s in range(n)]
    try:
        from sim_mock.virtual_d405 import VirtualD405

        frames = []
        for s, scene in enumerate(scenes):
            cam = VirtualD405(scene, seed=s)
            cam.connect()
            try:
                frames.append(cam.read(timeout_s=5.0))
            finally:
                cam.disconnect()
        return frames, np.asarray(NOMINAL_T_TASK_CAMERA), "virtual D405 (rs.software_device + driver filters)"
    except Exception as e:  # librealsense missing or refusing: render directly
        from sim_mock.virtual_d405 import DepthRenderer

        print(f"  (virtual D405 unavailable: {type(e).__name__}: {e}; using the ray-cast renderer)")
        rng = np.random.default_rng(0)
        frames = [
            DepthFrame(
                depth=DepthRenderer(sc, NOMINAL_T_TASK_CAMERA, NOMINAL_INTRINSICS).render(0.0005, rng),
                depth_scale=1e-4,
                intrinsics=NOMINAL_INTRINSICS,
                timestamp=0.0,
            )
            for sc in scenes
        ]
        return frames, np.asarray(NOMINAL_T_TASK_CAMERA), "ray-cast depth (open3d), no librealsense"


# ----------------------------------------------------------------------------------------------- FLOPs


def _linears(seq: torch.nn.Sequential) -> list[torch.nn.Linear]:
    return [m for m in seq if isinstance(m, torch.nn.Linear)]


def planning_flops(nets: StackNetworks, n: int, t: int, points: int) -> dict[str, float]:
    """Matrix-product FLOPs (2·MACs) of one plan as the planner computes it; elementwise work not counted.

    Policy: step 0 on the start only (1 row), steps 1..T−1 on N rows; the latent share of the first layer
    once per call. Reward: object branch + its fc1 share once; eef rows = 1 (the start) + N·T.
    """
    enc = nets.encoder
    convs = [enc.conv1, enc.conv2, enc.conv3, enc.conv4, enc.conv5]
    f_enc = sum(2.0 * c.in_channels * c.out_channels * points for c in convs)
    d = nets.decoder
    f_dec = sum(2.0 * lin.in_features * lin.out_features for lin in (d.fc1, d.fc2, d.fc3))
    actor = _linears(nets.policy.actor)
    lat = nets.policy.latent
    h1 = actor[0].out_features
    per_row = 2.0 * 3 * h1 + sum(2.0 * a.in_features * a.out_features for a in actor[1:])
    rows = 1 + (t - 1) * n
    f_pol = t * 2.0 * lat * h1 + rows * per_row
    r = nets.reward
    once = 2.0 * (r.obj_fc1.in_features * 128 + 128 * 128 + 128 * 128)
    per_eef = 2.0 * (3 * 128 + 128 * 128 + 128 * 128 + 128 * 64 + 64 * 1)
    f_rew = once + (1 + n * t) * per_eef
    return {"encoder": f_enc, "decoder (gate)": f_dec, "policy": f_pol, "reward": f_rew}


def naive_batched_flops(nets: StackNetworks, n: int, t: int) -> float:
    """FLOPs of policy + reward evaluated layer for layer on every row (latent concatenated to each)."""
    actor = _linears(nets.policy.actor)
    pol = n * t * sum(2.0 * a.in_features * a.out_features for a in actor)
    r = nets.reward
    lins = [r.obj_fc1, r.obj_fc2, r.eef_fc1, r.eef_fc2, r.fc1, r.fc2, r.fc3]
    return pol + n * (t + 1) * sum(2.0 * x.in_features * x.out_features for x in lins)


def matmul_gflops(reps: int = 40) -> tuple[float, float]:
    """numpy fp32 (6000×256) @ (256×128): (p50, best) GFLOP/s with numpy's default threads."""
    m, k, n = MATMUL
    rng = np.random.default_rng(0)
    a = rng.random((m, k), dtype=np.float32)
    b = rng.random((k, n), dtype=np.float32)
    out = np.empty((m, n), dtype=np.float32)
    for _ in range(5):
        np.matmul(a, b, out=out)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        np.matmul(a, b, out=out)
        ts.append(time.perf_counter() - t0)
    f = 2.0 * m * k * n / 1e9
    return f / float(np.median(ts)), f / float(np.min(ts))


def matmul_gflops_one_thread() -> tuple[float, float]:
    """The same, in a subprocess with OPENBLAS_NUM_THREADS=1 (numpy's BLAS threads are fixed at import)."""
    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).resolve().parent)!r}); "
        "from planner_latency import matmul_gflops; import json; print(json.dumps(matmul_gflops()))"
    )
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    p50, best = json.loads(out.stdout.strip().splitlines()[-1])
    return float(p50), float(best)


# ------------------------------------------------------------------------------------ PyTorch references


def _squash_t(raw: torch.Tensor, m: Manifest) -> torch.Tensor:
    lo = torch.tensor(m.action_box.min, dtype=raw.dtype)
    hi = torch.tensor(m.action_box.max, dtype=raw.dtype)
    return lo + (hi - lo) * torch.sigmoid(raw)


def _std_t(nets: StackNetworks, m: Manifest) -> torch.Tensor:
    s = nets.policy.log_std.exp()
    return s * s if m.noise.convention is NoiseConvention.STD_SQUARED else s


@torch.inference_mode()
def torch_eager_authors(
    nets: StackNetworks, m: Manifest, cloud: npt.NDArray[np.float32], eps: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64], int]:
    """Rollout by rollout, step by step, as ``example_code.py``: positions (N, T+1, 3), returns, argmax."""
    t_steps, n, _ = eps.shape
    emb = nets.encoder(torch.from_numpy(cloud[None]))  # (1, L), once per cloud
    lo, hi = m.action_box.min, m.action_box.max
    eps_t = torch.from_numpy(eps.astype(np.float32))
    rollouts, returns = [], []
    for i in range(n):
        current = torch.tensor([m.start], dtype=torch.float32)
        traj = [current.numpy().copy()]
        for t in range(t_steps):
            obs = nets.policy.observation(emb, current)
            mean = nets.policy.actor(obs)
            std = _std_t(nets, m)
            dist = torch.distributions.MultivariateNormal(mean, scale_tril=torch.diag(std))
            action = dist.loc + (dist.scale_tril @ eps_t[t, i].unsqueeze(-1)).squeeze(-1)  # = sample()
            clipped = action.clone()
            for axis in range(3):  # sigmoid_clip, axis by axis
                clipped[:, axis] = lo[axis] + (hi[axis] - lo[axis]) * torch.sigmoid(action[:, axis])
            current = current + (clipped - current)
            traj.append(current.numpy().copy())
        eef = torch.from_numpy(np.concatenate(traj, axis=0))  # (T+1, 3)
        r = nets.reward(eef, emb.repeat(t_steps + 1, 1)).sum().item()
        returns.append(m.return_normalisation.apply(np.float64(r), t_steps + 1))
        rollouts.append(np.concatenate(traj, axis=0))
    ret = np.asarray(returns, dtype=np.float64)
    return np.stack(rollouts), ret, int(np.argmax(ret))


def eager_one_thread(
    nets: StackNetworks, m: Manifest, cloud: npt.NDArray[np.float32], eps: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64], int]:
    """:func:`torch_eager_authors` on ONE torch thread, whatever the run's setting (restored after).

    Its ops are single rows (3 → 259 → 256 …), which a second thread cannot speed up; measured on this
    machine, 2 threads took 1.1 s per plan quiet but 3–59 s under load (OpenMP's per-op synchronisation),
    which would make the reference's figure, and a run's length, the load's rather than the method's."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return torch_eager_authors(nets, m, cloud, eps)
    finally:
        torch.set_num_threads(before)


@torch.inference_mode()
def torch_batched(
    nets: StackNetworks,
    m: Manifest,
    cloud: npt.NDArray[np.float32],
    eps: npt.NDArray[np.float64],
    latent_share: bool,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64], int]:
    """All rollouts of a step in one call; one reward call. ``latent_share``: use the export graphs' trick."""
    t_steps, n, _ = eps.shape
    emb = nets.encoder(torch.from_numpy(cloud[None]))
    eps_t = torch.from_numpy(eps.astype(np.float32))
    pos = torch.empty((n, t_steps + 1, 3))
    pos[:, 0] = torch.tensor(m.start, dtype=torch.float32)
    std = _std_t(nets, m)
    p = nets.policy
    first = p.actor[0]
    assert isinstance(first, torch.nn.Linear)
    rest = list(p.actor)[1:]
    for t in range(t_steps):
        cur = pos[:, t]
        if latent_share:
            share = F.linear(emb, first.weight[:, p.latent_slice()], first.bias)
            h = F.linear(cur, first.weight[:, p.eef_slice()]) + share
            for layer in rest:
                h = layer(h)
            mean = h
        else:
            mean = p.actor(p.observation(emb.expand(n, -1), cur))
        pos[:, t + 1] = _squash_t(mean + std * eps_t[t], m)
    eef = pos.reshape(-1, 3)
    if latent_share:
        from models.networks import RewardGraph

        r = RewardGraph(nets.reward)(emb, eef)
    else:
        r = nets.reward(eef, emb.expand(eef.shape[0], -1))
    raw = r.reshape(n, t_steps + 1).double().sum(dim=1).numpy()
    ret = m.return_normalisation.apply(raw, t_steps + 1)
    return pos.numpy(), ret, int(np.argmax(ret))


# ------------------------------------------------------------------------------------------------- helpers

CONFIGS: dict[str, tuple[str, int, bool]] = {
    "1": ("1 intra-op thread", 1, True),
    "2spin": ("2 intra-op threads, spinning", 2, True),
    "2": ("2 intra-op threads, no spinning", 2, False),
}


def stack_for(stack_dir: Path, threads: int, spinning: bool) -> ModelStack:
    """The verified stack with ``threads`` intra-op threads; ``spinning=False`` rebuilds its sessions from the
    verified bytes with ``session.intra_op.allow_spinning = 0`` (SessionSettings has no such option yet)."""
    import onnxruntime as ort

    stack = load_stack(stack_dir, intra_op_threads=threads, inter_op_threads=1)
    if spinning:
        return stack
    sessions = {}
    data = {}
    for role in StackRole:
        data[role] = stack.model_bytes(role)  # the bytes load_stack verified
        so = stack.settings.options()
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        sessions[role] = ort.InferenceSession(data[role], so, providers=list(stack.settings.providers))
    return ModelStack(stack.directory, stack.manifest, sessions, stack.settings, data)


SETTLE_S = 0.15
"""Time before each measurement of the interleaved rounds [s], spent busy-waiting on the calling thread.
numpy's OpenBLAS worker threads busy-wait ≈ 0.1 s after a matrix product (measured on this machine: 0.10–0.11 s
of CPU on the other core in the 0.3 s after one call; torch's ≈ 0.01 s, onnxruntime's none with spinning off),
which on 2 cores would run on the core the next measurement's second thread needs. The wait is busy, not a
sleep: after an idle pause of 0.05–0.2 s this machine ran the next ≈ 5 plans 15–20 % slower (measured: 16.8 vs
14.0 ms p50 with a sleep, 14.4 vs 13.9 ms with a busy wait), which would time a clocked-down core."""


def settle() -> None:
    """Let other libraries' idle-spinning threads go to sleep before a measurement (see :data:`SETTLE_S`)."""
    end = time.perf_counter() + SETTLE_S
    while time.perf_counter() < end:
        pass


def burst(f: Callable[[], object]) -> float:
    """Median wall time [s] of ROUND_BURST back-to-back calls of ``f``, after :func:`settle` and one untimed
    call (the first call after an idle pause runs on cold caches and a clocked-down core)."""
    settle()
    f()
    return float(np.median(timed(f, ROUND_BURST)))


def pct(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def timed(f: Callable[[], object], reps: int) -> list[float]:
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return ts


def ort_profile(stack_dir: Path, cloud: npt.NDArray[np.float32], threads: int) -> None:
    """Per-operator onnxruntime kernel time of one plan's policy and reward calls."""
    import onnxruntime as ort

    from models.session import SessionSettings

    print(f"\n  onnxruntime profile of the planner's graphs ({threads} intra-op thread(s)), per call:")
    m_stack = load_stack(stack_dir, intra_op_threads=threads)
    latent = m_stack.encode(cloud[None])
    rng = np.random.default_rng(0)
    for role, rows in ((StackRole.POLICY, 200), (StackRole.REWARD, 6001)):
        so = SessionSettings(intra_op_threads=threads).options()
        so.enable_profiling = True
        so.profile_file_prefix = str(Path(tempfile.gettempdir()) / f"planner_prof_{role.value}")
        # the graph as the planner runs it (load-time rewrite)
        data = rewrite_exp_activations((stack_dir / f"{role.value}.onnx").read_bytes()).model
        sess = ort.InferenceSession(data, so, providers=["CPUExecutionProvider"])
        eef = rng.uniform([-0.1, -0.45, 0.03], [0.1, -0.35, 0.1], (rows, 3)).astype(np.float32)
        for _ in range(20):
            sess.run(None, {"latent": latent, "eef": eef})
        events = json.loads(Path(sess.end_profiling()).read_text())
        agg: dict[str, float] = defaultdict(float)
        for ev in events:
            if ev.get("cat") == "Node" and ev["name"].endswith("_kernel_time"):
                agg[f"{ev['args']['op_name']} {ev['name'][: -len('_kernel_time')]}"] += ev["dur"] / 20
        total = sum(agg.values())
        print(f"    {role.value} ({rows} rows): {total:.0f} µs of kernels")
        for k, v in sorted(agg.items(), key=lambda kv: -kv[1])[:6]:
            print(f"      {v:8.0f} µs  {k}")


# ------------------------------------------------------------ the unrolled rollout graph vs per-step calls


def unroll_ab(stack_dir: Path, cloud: npt.NDArray[np.float32], configs: list[str], reps: int) -> None:
    """The plan's rollout stage with the load-time unrolled rollout graph (one onnxruntime call per block of
    rollouts) vs the per-step path (T policy calls with numpy between them), interleaved plan by plan, for
    each thread setting; and the largest position difference between the two."""
    print("\nrollout stage (200 × 30), unrolled graph vs per-step calls, interleaved plans, p50:")
    for cfg in configs:
        label, th, spinning = CONFIGS[cfg]
        if spinning and th > 1:
            continue
        stack = stack_for(stack_dir, th, spinning)
        unrolled, stepwise = Planner(stack), Planner(stack)
        stepwise._fast = OrtFastPath(stack, horizon=stepwise.horizon, unroll=False)
        assert unrolled._fast.unrolled and not stepwise._fast.unrolled
        ts: dict[str, list[float]] = defaultdict(list)
        for i in range(reps):
            pair = (("unrolled", unrolled), ("stepwise", stepwise))
            for name, planner in pair if i % 2 == 0 else pair[::-1]:  # alternate who goes first
                ts[name].append(planner.plan(cloud, seed=i).timings.rollouts)
        d = float(np.abs(unrolled.plan(cloud, seed=0).rollouts - stepwise.plan(cloud, seed=0).rollouts).max())
        u, s_ = (float(np.median(ts[k])) * 1e3 for k in ("unrolled", "stepwise"))
        print(f"  {label}: unrolled {u:.2f} ms, per-step {s_:.2f} ms ({s_ / u:.2f}×); max |Δpos| {d:.1e} m")
        del unrolled, stepwise
        gc.collect()


# ------------------------------------------------------------ the load-time Selu rewrite, policy call A/B


def rewrite_ab(stack_dir: Path, cloud: npt.NDArray[np.float32], reps: int) -> None:
    """Policy call (200 rows, 1 thread) through the verified session vs the planner's rewritten session,
    interleaved call by call; and the largest output difference between the two."""
    stack = load_stack(stack_dir)
    fast = OrtFastPath(stack)
    verified = stack._sessions[StackRole.POLICY]
    latent = stack.encode(cloud[None])
    rng = np.random.default_rng(0)
    box = stack.manifest.action_box
    eef = box.squash(rng.standard_normal((200, 3))).astype(np.float32)
    feeds = {"latent": latent, "eef": eef}
    ts: dict[str, list[float]] = defaultdict(list)
    for _ in range(reps):
        t0 = time.perf_counter()
        verified.run(["mean", "log_std"], feeds)
        t1 = time.perf_counter()
        fast.policy(latent, eef)
        t2 = time.perf_counter()
        ts["verified"].append(t1 - t0)
        ts["rewritten"].append(t2 - t1)
    d = float(np.abs(verified.run(["mean"], feeds)[0] - fast.policy(latent, eef)[0]).max())
    v, r = (float(np.median(ts[k])) * 1e6 for k in ("verified", "rewritten"))
    print(
        f"\npolicy call, 200 rows, 1 thread ({reps} interleaved calls; rewritten "
        f"{dict(fast.rewrites['policy'])}): "
        f"verified graph p50 {v:.0f} µs, planner's rewritten graph p50 {r:.0f} µs "
        f"(−{(v - r) * (stack.manifest.horizon - 1) / 1e3:.2f} ms per plan); max |Δmean| {d:.1e}"
    )


# ---------------------------------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=200, help="timed capture→decision runs per setting")
    ap.add_argument(
        "--configs",
        nargs="+",
        default=["1", "2", "2spin"],
        help="the stack's onnxruntime settings: 1 = one intra-op thread; 2spin = two, spinning (onnxruntime's"
        " default, what SessionSettings gives today); 2 = two, spinning off. The planner turns k intra-op "
        "threads into k concurrent rollout blocks on one-thread sessions (runtime.planner.ort_fast_path), so "
        "2spin and 2 plan alike; torch gets k threads",
    )
    ap.add_argument("--eager-plans", type=int, default=2, help="timed runs of the authors'-style reference")
    ap.add_argument("--torch-plans", type=int, default=30, help="timed runs of each batched torch version")
    ap.add_argument("--frames", type=int, default=4, help="distinct scenes cycled through")
    ap.add_argument("--profile", action="store_true", help="print an onnxruntime per-operator profile")
    args = ap.parse_args()

    print(
        "planner capture→decision benchmark (wall time, shared 2-core machine: noisy); load average "
        + " ".join(f"{x:.2f}" for x in os.getloadavg())
    )
    # random weights + an uncalibrated gate: every plan is refused and the planner would log a warning per
    # plan; counted below instead of printed (printing is not part of the decision being timed)
    logging.getLogger("runtime.planner").setLevel(logging.ERROR)
    nets = StackNetworks.random(0)
    tmp = Path(tempfile.mkdtemp(prefix="planner_bench_"))
    try:
        run(args, nets, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run(args: argparse.Namespace, nets: StackNetworks, tmp: Path) -> None:
    """The benchmark proper (``tmp``: a scratch folder for the exported stack)."""
    stack_dir = tmp / "stack"
    export_stack(nets, paper_stack_spec(data="random weights (benchmark)", tool="benchmarks"), stack_dir)
    frames, T_task_camera, source = capture_frames(args.frames)
    perception = Perception(PerceptionSettings(), T_task_camera)
    clouds = [perception.perceive(f).points for f in frames]
    stack0 = load_stack(stack_dir)
    m = stack0.manifest
    n, t = m.rollouts, m.horizon
    print(f"frames: {len(frames)} × {frames[0].depth.shape[1]}×{frames[0].depth.shape[0]} from {source}")
    print(f"stack: random weights, N = {n} rollouts × T = {t} steps, noise {m.noise.convention.value}")

    flops = planning_flops(nets, n, t, m.points)
    total_flops = sum(flops.values())
    gf = [matmul_gflops()]
    print(
        "FLOPs per plan (matrix products): "
        + ", ".join(f"{k} {v / 1e6:.1f} M" for k, v in flops.items())
        + f"; total {total_flops / 1e6:.0f} MFLOP (layer-for-layer batched would be "
        f"{naive_batched_flops(nets, n, t) / 1e6:.0f} MFLOP for policy + reward)"
    )

    # ------------------------------------------------------------------- ours, per onnxruntime setting
    ours: dict[str, dict[str, list[float]]] = {}
    statuses: dict[str, int] = defaultdict(int)
    for cfg in args.configs:
        threads, spinning = CONFIGS[cfg][1:]
        planner = Planner(stack_for(stack_dir, threads, spinning), PlannerSettings())
        for i in range(5):
            planner.plan(clouds[i % len(clouds)], seed=i)
        rec: dict[str, list[float]] = defaultdict(list)
        for i in range(args.plans):
            t0 = time.perf_counter()
            perceived = perception.perceive(frames[i % len(frames)])
            t1 = time.perf_counter()
            r = planner.plan(perceived.points, seed=i)
            t2 = time.perf_counter()
            rec["capture→decision"].append(t2 - t0)
            rec["perception"].append(t1 - t0)
            rec["plan"].append(t2 - t1)
            for k in ("encode", "gate", "rollouts", "reward"):
                rec[k].append(getattr(r.timings, k))
            statuses[r.status.value] += 1
        ours[cfg] = rec
        del planner
        gc.collect()  # frees the sessions and their thread pools before the next setting
        gf.append(matmul_gflops())
    print(f"plan statuses over the timed runs (random weights, uncalibrated gate): {dict(statuses)}")

    gf1 = matmul_gflops_one_thread()
    gf_p50 = float(np.median([g[0] for g in gf]))
    gf_best = max(g[1] for g in gf)
    print(
        f"numpy fp32 {MATMUL[0]}×{MATMUL[1]} @ {MATMUL[1]}×{MATMUL[2]}: p50 {gf_p50:.0f} GFLOP/s "
        f"(per measurement: {', '.join(f'{g[0]:.0f}' for g in gf)}; best {gf_best:.0f}); "
        f"1 thread: p50 {gf1[0]:.0f}, best {gf1[1]:.0f} GFLOP/s"
    )
    floor_ms = total_flops / (gf_p50 * 1e9) * 1e3
    floor_best_ms = total_flops / (gf_best * 1e9) * 1e3
    floor1_ms = total_flops / (gf1[0] * 1e9) * 1e3
    print(
        f"FLOP floor of planning: {floor_ms:.2f} ms at the p50 throughput "
        f"({floor_best_ms:.2f} ms at the best; "
        f"{floor1_ms:.2f} ms at the 1-thread p50)"
    )

    print("\nours (onnxruntime), ms:             p50      p99")
    for cfg, rec in ours.items():
        print(f"  {CONFIGS[cfg][0]}")
        for k in ("capture→decision", "perception", "plan", "encode", "gate", "rollouts", "reward"):
            p50, p99 = pct(rec[k])
            print(f"    {k:18s}        {p50:8.2f} {p99:8.2f}")

    # ------------------------------------------------------------------------------- references
    cloud = clouds[0].astype(np.float32)
    eps = draw_noise(0, n, t)
    ours_plan = Planner(load_stack(stack_dir)).plan(cloud, seed=0)
    refs: dict[str, tuple[float, float]] = {}
    print("\nreferences (same weights, same noise), ms per plan:")
    for th in sorted({CONFIGS[c][1] for c in args.configs}):
        torch.set_num_threads(th)
        ea_pos, _, ea_idx = eager_one_thread(nets, m, cloud, eps)
        ea = timed(lambda: eager_one_thread(nets, m, cloud, eps), args.eager_plans)
        b_pos, _, b_idx = torch_batched(nets, m, cloud, eps, latent_share=False)
        bt = timed(lambda: torch_batched(nets, m, cloud, eps, latent_share=False), args.torch_plans)
        s_pos, _, s_idx = torch_batched(nets, m, cloud, eps, latent_share=True)
        st = timed(lambda: torch_batched(nets, m, cloud, eps, latent_share=True), args.torch_plans)
        refs[f"a{th}"], refs[f"b{th}"], refs[f"s{th}"] = pct(ea), pct(bt), pct(st)
        for name, pos, idx, ts in (
            ("(a) torch eager, authors' style (1 thread)", ea_pos, ea_idx, ea),
            ("(b) torch batched, layer for layer", b_pos, b_idx, bt),
            ("(b') torch batched, latent share once", s_pos, s_idx, st),
        ):
            p50, p99 = pct(ts)
            same = (
                "same choice"
                if idx == ours_plan.chosen_index
                else f"CHOSE {idx} vs ours {ours_plan.chosen_index}"
            )
            dmax = float(np.abs(pos - ours_plan.rollouts).max())
            print(
                f"  torch threads {th}: {name:44s} p50 {p50:9.2f}  p99 {p99:9.2f}  "
                f"(n={len(ts)}; max |Δpos| vs ours {dmax:.1e} m, {same})"
            )

    # ----------------------------------------------------------------------------------- ratios
    print(
        "\nratios from interleaved rounds (each round times ours, (b), (b'), the matmul throughput and, in"
        " the "
        "first rounds, (a) back to back, so slow load changes hit all alike; ours, (b) and (b') each as the "
        f"median of a burst of {ROUND_BURST} calls; median of per-round ratios; "
        "the torch references include their encoder call):"
    )
    for cfg in args.configs:
        label, th, spinning = CONFIGS[cfg]
        if spinning and th > 1:
            continue  # the planner runs it as "2" (one-thread sessions); not worth the rounds
        torch.set_num_threads(th)
        plan_once = Planner(stack_for(stack_dir, th, spinning)).plan
        rounds: dict[str, list[float]] = defaultdict(list)
        for rnd in range(args.torch_plans):
            # each a short burst (burst(): the p50 of ROUND_BURST back-to-back calls after one untimed call,
            # as in the timed runs above: a single call after another library's work measures its cold start,
            # not its cost), each started on an idle machine (settle(): another library's idle threads may still
            # be spinning on a core)
            o = burst(functools.partial(plan_once, cloud, seed=0))
            bt_r = burst(lambda: torch_batched(nets, m, cloud, eps, latent_share=False))
            st_r = burst(lambda: torch_batched(nets, m, cloud, eps, latent_share=True))
            settle()
            g = matmul_gflops(reps=10)[0]
            rounds["ours"].append(o)
            rounds["b"].append(bt_r / o)
            rounds["s"].append(st_r / o)
            rounds["floor"].append(o / (total_flops / (g * 1e9)))
            if rnd < args.eager_plans:
                settle()
                eager_one_thread(nets, m, cloud, eps)  # one untimed call, as burst() gives the others
                rounds["a"].append(timed(lambda: eager_one_thread(nets, m, cloud, eps), 1)[0] / o)
        med = {k: float(np.median(v)) for k, v in rounds.items()}
        print(
            f"  {label} (torch {th} thread(s)), {args.torch_plans} rounds: "
            f"ours p50 {med['ours'] * 1e3:.2f} ms | "
            f"vs (a) {med['a']:5.1f}× (≥ 10) | vs (b) {med['b']:4.2f}× (≥ 2) | vs (b') {med['s']:4.2f}× | "
            f"ours / floor {med['floor']:4.2f} (≤ 3; floor at numpy's default threads)"
            + (
                f" | ours / 1-thread floor {med['ours'] * 1e3 / floor1_ms:4.2f} (like for like)"
                if th == 1 and (os.cpu_count() or 1) > 1
                else ""
            )
        )
        del plan_once
        gc.collect()
    print("load average at the end: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    if args.profile:
        ort_profile(stack_dir, cloud, 1)
    unroll_ab(stack_dir, clouds[0].astype(np.float32), args.configs, reps=min(100, args.plans))
    rewrite_ab(stack_dir, clouds[0].astype(np.float32), reps=200)


if __name__ == "__main__":
    main()
