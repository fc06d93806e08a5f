"""Clouds of mock-cell scenes as the runtime would see them, generated in worker processes and cached.

One cloud: ``generate_scene(SceneParams(seed))`` (nominal tissue, attachment drawn from the seed) → the
virtual D405's depth render with its noise model (:class:`sim_mock.virtual_d405.DepthRenderer`) at the
nominal ``T_task_camera`` → ``DepthFrame`` → :class:`runtime.perception.Perception` (the runtime's pipeline,
default settings, or a stack's own for its evaluation) → 256 task-frame points. The evaluation scenes, and
since session 6 the training scenes too (``DataParams.camera``), go through the full
:class:`~sim_mock.virtual_d405.VirtualD405` (``rs.software_device`` + the real driver's post-processing
filters: exactly what the sim cell's runtime perceives) at about the renderer's cost (≈ 20 clouds/s on two
workers). Training on the renderer alone left a train/deploy gap: its clouds differ from the driver's by
1.3 mm mean nearest-neighbour distance, and the reward's peak sat 2 mm off in y on held-out scenes only.
The ground-truth attachment ``scene.attachment_task`` is kept beside it (training labels for demos/oracle
and evaluation only; never a network input).

Caching: the seeds are split into chunks of ``CHUNK`` clouds, each written as ``chunk_NNNNN.npz`` into
``<cache_root>/<label>-<key>/`` where ``key`` hashes the seeds, noise, camera pose, intrinsics, filter and
perception settings; chunks already on disk are loaded, so an interrupted run resumes. The depth noise is
seeded by the scene seed, so a chunk is deterministic whichever worker renders it.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from enum import Enum
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from models.errors import ModelError
from models.training.progress import log, progress

if TYPE_CHECKING:
    from runtime.perception import PerceptionSettings

__all__ = ["CHUNK", "CloudSet", "CloudSource", "cloud_settings_key", "render_scene_clouds", "scene_clouds"]

CHUNK = 50
"""Clouds per cache file."""


@dataclass(frozen=True, eq=False)
class CloudSet:
    """Clouds with their ground truth.

    Attributes:
        points: shape (N, 256, 3) float32 [m], task frame (the perception output).
        attachments: ground-truth attachment points, shape (N, 3) float64 [m], task frame.
        seeds: scene seeds, shape (N,) int64.
    """

    points: npt.NDArray[np.float32]
    attachments: npt.NDArray[np.float64]
    seeds: npt.NDArray[np.int64]

    def __post_init__(self) -> None:
        n = self.points.shape[0]
        if self.points.ndim != 3 or self.points.shape[2] != 3:
            raise ModelError(f"points must have shape (N, P, 3), got {self.points.shape}")
        if self.attachments.shape != (n, 3) or self.seeds.shape != (n,):
            raise ModelError(
                f"attachments (N, 3) and seeds (N,) must match points (N={n}), got "
                f"{self.attachments.shape}, {self.seeds.shape}"
            )

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def subset(self, index: npt.ArrayLike) -> CloudSet:
        i = np.asarray(index)
        return CloudSet(self.points[i], self.attachments[i], self.seeds[i])


def _camera_setup(perception: PerceptionSettings | None = None) -> dict[str, object]:
    from hardware.depth_filters import DepthFilterSettings
    from runtime.perception import PerceptionSettings
    from sim_mock.cell_geometry import NOMINAL_INTRINSICS, NOMINAL_T_TASK_CAMERA

    return {
        "T_task_camera": np.round(np.asarray(NOMINAL_T_TASK_CAMERA), 12).tolist(),
        "intrinsics": asdict(NOMINAL_INTRINSICS),
        "filters": asdict(DepthFilterSettings()),
        "perception": (PerceptionSettings() if perception is None else perception).to_dict(),
    }


def cloud_settings_key(
    seeds: Sequence[int], noise_std: float, source: CloudSource, perception: PerceptionSettings | None = None
) -> str:
    """12-hex-digit hash of what determines the clouds of ``seeds`` (``perception``: default settings if None)."""
    blob = json.dumps(
        {
            "seeds": [int(s) for s in seeds],
            "noise_std": float(noise_std),
            "setup": _camera_setup(perception),
            "source": source.value,
            "v": 2,
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


_WORKER: dict[str, object] = {}


class CloudSource(str, Enum):
    """Which camera path renders the depth (see :func:`render_scene_clouds`)."""

    RENDERER = "renderer"
    VIRTUAL_D405 = "virtual_d405"


def render_scene_clouds(
    seeds: Sequence[int],
    noise_std: float,
    camera: CloudSource | None = None,
    perception: PerceptionSettings | None = None,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64]]:
    """Clouds (n, 256, 3) float32 [m] and attachments (n, 3) [m] of the scenes ``seeds``, in this process.

    ``camera``: :attr:`CloudSource.RENDERER` (default, training) renders with
    :class:`~sim_mock.virtual_d405.DepthRenderer` (noise seeded by the scene seed) and wraps the image in a
    ``DepthFrame``; :attr:`CloudSource.VIRTUAL_D405` reads a :class:`~sim_mock.virtual_d405.VirtualD405`
    (librealsense software device + the driver's filters: what the sim cell's runtime sees; noise seeded by
    ``seeds[0]``). ``perception``: the settings (default ``PerceptionSettings()``; evaluation passes a stack's
    own, from its manifest). One :class:`~runtime.perception.Perception` per process and settings (its crop
    footprint cached).
    Raises :class:`ModelError` naming the seed if perception refuses a cloud.
    """
    from hardware.camera import DepthFrame
    from runtime.perception import Perception, PerceptionError, PerceptionSettings
    from sim_mock.cell_geometry import D405_DEPTH_SCALE, NOMINAL_INTRINSICS, NOMINAL_T_TASK_CAMERA
    from sim_mock.scene import generate_scene
    from sim_mock.scene_params import SceneParams
    from sim_mock.virtual_d405 import DepthRenderer, VirtualD405

    source = CloudSource.RENDERER if camera is None else camera
    settings = PerceptionSettings() if perception is None else perception
    per = _WORKER.get("perception")
    if not isinstance(per, Perception) or per.settings != settings:
        per = Perception(settings, NOMINAL_T_TASK_CAMERA)
        _WORKER["perception"] = per
    seeds = [int(s) for s in seeds]
    pts = np.empty((len(seeds), per.settings.n_points, 3), np.float32)
    att = np.empty((len(seeds), 3))
    if not seeds:
        return pts, att
    cam: VirtualD405 | None = None
    if source is CloudSource.VIRTUAL_D405:
        cam = VirtualD405(
            generate_scene(SceneParams(seed=seeds[0])),
            NOMINAL_T_TASK_CAMERA,
            noise_std=noise_std,
            seed=seeds[0],
        )
        cam.connect()
    try:
        for i, s in enumerate(seeds):
            scene = generate_scene(SceneParams(seed=s))
            if cam is not None:
                cam.set_scene(scene)
                frame = cam.read()
            else:
                depth = DepthRenderer(scene, NOMINAL_T_TASK_CAMERA, NOMINAL_INTRINSICS).render(
                    noise_std, np.random.default_rng([s, 405])
                )
                frame = DepthFrame(
                    depth=depth,
                    depth_scale=D405_DEPTH_SCALE,
                    intrinsics=NOMINAL_INTRINSICS,
                    timestamp=0.0,
                    frame_number=i,
                    serial="sim-d405",
                )
            try:
                cloud = per.perceive(frame)
            except PerceptionError as e:
                raise ModelError(f"perception refused the cloud of scene seed {s}: {e}") from e
            pts[i] = cloud.points
            att[i] = scene.attachment_task
    finally:
        if cam is not None:
            cam.disconnect()
    return pts, att


def _chunk_job(args: tuple[list[int], float, str, str, PerceptionSettings | None]) -> str:
    seeds, noise_std, path, source, perception = args
    pts, att = render_scene_clouds(seeds, noise_std, CloudSource(source), perception)
    tmp = path + ".tmp.npz"
    np.savez(tmp, points=pts, attachments=att, seeds=np.asarray(seeds, np.int64))
    os.replace(tmp, path)
    return path


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def _single_threaded_children() -> Iterator[None]:
    """One BLAS/OpenMP thread per worker process (2 workers on 2 cores: more threads only contend)."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _load(path: Path) -> CloudSet:
    with np.load(path) as z:
        return CloudSet(z["points"], z["attachments"], z["seeds"])


def scene_clouds(
    seeds: Sequence[int],
    cache_root: str | Path,
    label: str,
    noise_std: float,
    workers: int = 2,
    show_progress: bool = True,
    source: CloudSource = CloudSource.RENDERER,
    perception: PerceptionSettings | None = None,
) -> CloudSet:
    """The clouds of scenes ``seeds`` (in order): rendered by ``workers`` processes or read from the cache.

    ``perception``: the settings the depth frames are processed with (default ``PerceptionSettings()``).
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ModelError(f"{label}: no scene seeds given")
    folder = Path(cache_root) / f"{label}-{cloud_settings_key(seeds, noise_std, source, perception)}"
    folder.mkdir(parents=True, exist_ok=True)
    chunks = [seeds[i : i + CHUNK] for i in range(0, len(seeds), CHUNK)]
    paths = [folder / f"chunk_{i:05d}.npz" for i in range(len(chunks))]
    todo = [
        (c, float(noise_std), str(p), source.value, perception)
        for c, p in zip(chunks, paths, strict=True)
        if not p.exists()
    ]
    if todo:
        n_todo = sum(len(job[0]) for job in todo)
        log(f"{label}: rendering {n_todo} of {len(seeds)} clouds with {workers} worker(s) into {folder}")
        with progress(f"clouds {label}", n_todo, show_progress) as advance:
            if workers <= 1 or len(todo) == 1:
                for job in todo:
                    _chunk_job(job)
                    advance(len(job[0]))
            else:
                sizes = {job[2]: len(job[0]) for job in todo}
                with (
                    _single_threaded_children(),
                    ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool,
                ):
                    for done in pool.map(_chunk_job, todo):
                        advance(sizes[done])
    parts = [_load(p) for p in paths]
    out = CloudSet(
        np.concatenate([p.points for p in parts]),
        np.concatenate([p.attachments for p in parts]),
        np.concatenate([p.seeds for p in parts]),
    )
    if out.seeds.tolist() != seeds:
        raise ModelError(f"{label}: cache {folder} holds other seeds than asked; delete it to regenerate")
    return out
