"""The arm, its limits and random setpoint triples for the supervisor's fused-pass tests (shared by the
Python pass's and the kernel's property tests)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from hardware.robot_description import urdf
from safety import JointLimits, ToolKinematics, joint_limits_from_urdf

N = 7
T_FLANGE_TCP = np.eye(4)
T_FLANGE_TCP[:3, 3] = [0.0, 0.0, 0.15]
URDF = urdf("med7", T_FLANGE_TCP)
KIN = ToolKinematics(URDF)
HOME = np.array([0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0])
JL = joint_limits_from_urdf(URDF, margin=math.radians(5.0), velocity_scale=0.5, a_max=5.0, max_step=0.005)
# the step limit binding (max_step < v_max·dt at dt = 5 ms), so that it is not hidden behind the velocity limit
JL_STEP = joint_limits_from_urdf(URDF, margin=math.radians(5.0), velocity_scale=0.5, a_max=5.0, max_step=0.001)
SLACK = 1e-9


def setpoint_triple(
    rng: np.random.Generator, jl: JointLimits, scale: float, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(q, q1, q2, q_meas) [rad], each shape (n,): q2 within the joint ranges about their middle, then the
    velocity ±v_max·scale and acceleration ±a_max·scale drawn per joint [rad/s, rad/s²] over the period
    ``dt`` [s], and a measured position within ±0.02·scale rad of q1."""
    n = jl.n
    mid = 0.5 * (jl.lower + jl.upper)
    base = mid + rng.uniform(-0.5, 0.5, n) * (jl.upper - jl.lower) * min(scale, 0.6)
    v = rng.uniform(-1.0, 1.0, n) * jl.v_max * scale
    acc = rng.uniform(-1.0, 1.0, n) * jl.a_max * scale
    q2 = base
    q1 = q2 + v * dt
    q = 2.0 * q1 - q2 + acc * dt * dt
    qm = q1 + rng.uniform(-1.0, 1.0, n) * 0.02 * scale
    return q, q1, q2, qm


def on_edge(g: Callable[[float], float], x: float, bound: float, beyond: bool, direction: float) -> float:
    """The last float x (moving along ``direction``) with g(x) <= bound, or the first one past it (``beyond``);
    g must grow along ``direction`` and x start within a few ulp of the edge (at most 10 000 ulp are walked)."""
    toward = math.inf if direction > 0 else -math.inf
    for _ in range(10_000):
        if g(x) <= bound:
            break
        x = float(np.nextafter(x, -toward))
    for _ in range(10_000):
        nxt = float(np.nextafter(x, toward))
        if not g(nxt) <= bound:
            break
        x = nxt
    return float(np.nextafter(x, toward)) if beyond else x
