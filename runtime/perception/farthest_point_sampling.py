"""Deterministic farthest-point sampling (FPS) of exactly n points.

Rule (documented so training and runtime agree bit for bit):

1. The first sample is the point farthest (Euclidean, float64) from the centre of the cloud's axis-aligned
   bounding box ``(min + max) / 2``; ties go to the lowest input index.
2. Each next sample is the point whose squared distance (float32) to its nearest sample so far is largest;
   ties go to the point that comes first in the internal order: ascending ``x`` quantised to 65536 steps over
   the cloud's x-range, then input index.
3. When the largest such distance is 0 the cloud has fewer distinct points than requested: the sampler refuses
   (``TooFewPoints`` at stage SAMPLING, with the number of distinct points) rather than repeat a point.

The result is a pure function of the input array; permuting the input permutes nothing in the output (the same
points, in the same selection order) except when two candidates tie exactly.

Speed: the points are kept sorted by quantised x, so after each pick only the slab ``|x − x_q| <= R`` (R the
current covering radius, slightly inflated) is updated — every point outside it is provably farther from the
new sample than from its nearest earlier one. The update is exact: the result equals the plain O(N·n)
algorithm.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
import numpy.typing as npt

from runtime.perception.errors import InvalidPerceptionSettings, NonFiniteInput, TooFewPoints
from runtime.perception.stage import PerceptionStage

__all__ = ["farthest_point_sampling"]

_KEY_STEPS = 65535.0
_SLAB_INFLATE = 1.0001  # ≫ 1 + 3·2⁻²⁴: float32 rounding shrinks a squared distance by less than that
_SLAB_PAD = 1e-9  # [m per m of |x|], ≫ the float64 rounding of the slab bounds and their keys


def farthest_point_sampling(points: npt.NDArray[np.floating], n: int) -> npt.NDArray[np.intp]:
    """Indices of ``n`` points chosen by deterministic farthest-point sampling.

    Args:
        points: shape (N, 3) [m], finite, N >= n.
        n: number of samples, >= 1.
    Returns:
        shape (n,) indices into ``points``, in selection order (the first is the start point), all distinct.
    Raises:
        NonFiniteInput: ``points`` holds NaN/inf.
        TooFewPoints: N < n, or fewer than n distinct points (stage SAMPLING).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InvalidPerceptionSettings("n_points", n, "an integer >= 1")
    n = int(n)
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InvalidPerceptionSettings("points.shape", pts.shape, "(N, 3)")
    total = int(pts.shape[0])
    bad = int(np.count_nonzero(~np.isfinite(pts)))
    if bad:
        raise NonFiniteInput("points", bad, pts.size)
    if total < n:
        raise TooFewPoints(PerceptionStage.SAMPLING, total, n)

    cols = np.ascontiguousarray(pts.T, dtype=np.float64)  # (3, N)
    centre = 0.5 * (cols.min(axis=1) + cols.max(axis=1))
    c = cols - centre[:, None]
    np.multiply(c, c, out=c)
    start = int(np.argmax(c[0] + c[1] + c[2]))

    # internal order: stable sort by quantised x (radix sort on uint16 keys)
    q32 = cols.astype(np.float32)
    x64 = q32[0].astype(np.float64)
    x_lo = float(x64.min())
    span = float(x64.max()) - x_lo
    scale = _KEY_STEPS / span if span > 0.0 else 0.0
    keys = ((x64 - x_lo) * scale).astype(np.uint16)
    order = np.argsort(keys, kind="stable")
    key_list = keys[order].tolist()
    q = np.take(q32, order, axis=1)  # (3, N) float32, C-contiguous, sorted
    xs = q[0]
    pos = int(np.flatnonzero(order == start)[0])

    dist = np.full(total, np.inf, dtype=np.float32)
    diff = np.empty_like(q)
    d2 = np.empty(total, dtype=np.float32)
    chosen = [0] * n
    i = pos
    a, b = 0, total
    for k in range(n):
        if k:
            r2 = dist.item(i)
            if r2 <= 0.0:
                raise TooFewPoints(PerceptionStage.SAMPLING, k, n)
            xq = float(xs.item(i))
            r = math.sqrt(r2) * _SLAB_INFLATE + _SLAB_PAD * (abs(xq) + 1.0)
            a = bisect.bisect_left(key_list, math.floor((xq - r - x_lo) * scale) - 1)
            b = bisect.bisect_right(key_list, math.floor((xq + r - x_lo) * scale) + 1)
        chosen[k] = i
        dv = diff[:, a:b]
        tv = d2[a:b]
        np.subtract(q[:, a:b], q[:, i : i + 1], out=dv)
        np.multiply(dv, dv, out=dv)
        np.add(dv[0], dv[1], out=tv)
        np.add(tv, dv[2], out=tv)
        sv = dist[a:b]
        np.minimum(sv, tv, out=sv)
        i = int(dist.argmax())
    return order[np.asarray(chosen, dtype=np.intp)]
