"""The mock cell's TRUE frames: a seeded perturbation of the nominal geometry, for calibration tests.

A real cell is never built exactly as drawn: the camera bracket, the tool and the table sit a little off. The
sim cell draws its true frames once per seed (:func:`draw_true_frames`); the virtual D405, the fiducial and
the operator stand-ins use them, while the runtime only ever sees what calibration recovers.

Perturbation model (all uniform, independent, from ``numpy.random.default_rng(SeedSequence([seed, 0xCA1B]))``
so the scene's own seeded draws are untouched). "Translation ±m" is per axis in [-m, m]; "rotation ±a" is a
rotation by an angle uniform in [-a, a] about a uniformly random axis. Defaults (:class:`FramePerturbation`):

- camera ``T_base_camera``: ±10 mm, ±2°, applied in the camera frame (``T_nominal @ δ``: the bracket's
  position and pointing error, rotating about the optical centre);
- tool ``T_flange_tcp``: a bend ±1° about the flange origin plus ±2 mm per axis at the tip
  (``δ @ T_nominal``; at 0.15 m a 1° bend alone moves the tip 2.6 mm);
- task ``T_base_task``: ±5 mm, ±1°, applied in the task frame (``T_nominal @ δ``: the table/fixture placement;
  the tissue, the table and the marks all sit in the TRUE task frame);
- fiducial sphere centre in the flange frame: ±1 mm per axis (mounting tolerance of the sphere's stalk).

With ``perturb=False`` every frame is exactly nominal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from sim_mock.cell_geometry import NOMINAL_T_BASE_TASK, NOMINAL_T_TASK_CAMERA
from sim_mock.errors import SimError
from sim_mock.fiducial import NOMINAL_FIDUCIAL_FLANGE

__all__ = ["FramePerturbation", "TrueFrames", "nominal_T_base_camera", "draw_true_frames"]

FloatArray = npt.NDArray[np.float64]

_STREAM = 0xCA1B
"""Second entry of the seed sequence: keeps these draws independent of the scene's (same seed)."""


def _frozen(a: npt.ArrayLike) -> FloatArray:
    arr = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def _check_rigid(T: npt.ArrayLike, name: str) -> FloatArray:
    a = np.asarray(T, dtype=np.float64)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise SimError(f"{name} must be a finite (4, 4) transform, got shape {a.shape}")
    R = a[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or not math.isclose(np.linalg.det(R), 1.0, abs_tol=1e-9):
        raise SimError(f"{name} rotation must be orthonormal with det +1, got\n{R}")
    if not np.allclose(a[3], [0.0, 0.0, 0.0, 1.0]):
        raise SimError(f"{name} last row must be [0, 0, 0, 1], got {a[3].tolist()}")
    return _frozen(a)


@dataclass(frozen=True)
class FramePerturbation:
    """Largest perturbation of each true frame from nominal (see the module docstring for how applied).

    Attributes:
        camera_translation [m], camera_rotation [rad]: ``T_base_camera`` (defaults 10 mm, 2°).
        tool_translation [m], tool_rotation [rad]: ``T_flange_tcp`` tip offset and bend (defaults 2 mm, 1°).
        task_translation [m], task_rotation [rad]: ``T_base_task`` (defaults 5 mm, 1°).
        fiducial_translation [m]: sphere centre on the flange (default 1 mm).
    """

    camera_translation: float = 0.010
    camera_rotation: float = math.radians(2.0)
    tool_translation: float = 0.002
    tool_rotation: float = math.radians(1.0)
    task_translation: float = 0.005
    task_rotation: float = math.radians(1.0)
    fiducial_translation: float = 0.001

    def __post_init__(self) -> None:
        for name, bound in (
            ("camera_translation", 0.05),
            ("tool_translation", 0.02),
            ("task_translation", 0.05),
            ("fiducial_translation", 0.01),
            ("camera_rotation", math.radians(10.0)),
            ("tool_rotation", math.radians(5.0)),
            ("task_rotation", math.radians(5.0)),
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= bound):
                unit = "m" if "translation" in name else "rad"
                raise SimError(f"perturbation {name} must lie in [0, {bound:.4g}] {unit}, got {v!r}")


@dataclass(frozen=True, eq=False)
class TrueFrames:
    """The mock cell's true geometry (``T_a_b`` maps frame-b coordinates to frame a), [m].

    Attributes:
        T_base_camera: D405 depth optical frame in the base, shape (4, 4).
        T_flange_tcp: cautery tip in ``link_ee``, shape (4, 4).
        T_base_task: the models' task frame (tissue, table, marks) in the base, shape (4, 4).
        fiducial_flange: centre of the fiducial sphere in ``link_ee`` [m], shape (3,).
        seed: the seed drawn from; perturbed: False when every frame is exactly nominal.
    """

    T_base_camera: FloatArray
    T_flange_tcp: FloatArray
    T_base_task: FloatArray
    fiducial_flange: FloatArray
    seed: int
    perturbed: bool

    def __post_init__(self) -> None:
        for name in ("T_base_camera", "T_flange_tcp", "T_base_task"):
            object.__setattr__(self, name, _check_rigid(getattr(self, name), name))
        o = np.asarray(self.fiducial_flange, dtype=np.float64)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise SimError(f"fiducial_flange must be finite with shape (3,), got {o}")
        object.__setattr__(self, "fiducial_flange", _frozen(o))

    @property
    def T_task_camera(self) -> FloatArray:
        """Camera pose in the true task frame (the virtual D405's ``T_task_camera``), shape (4, 4) [m]."""
        return np.asarray(np.linalg.inv(self.T_base_task) @ self.T_base_camera, dtype=np.float64)


def nominal_T_base_camera() -> FloatArray:
    """Nominal ``T_base_camera`` = ``NOMINAL_T_BASE_TASK @ NOMINAL_T_TASK_CAMERA``, shape (4, 4) [m]."""
    return _frozen(np.asarray(NOMINAL_T_BASE_TASK) @ np.asarray(NOMINAL_T_TASK_CAMERA))


def _delta(rng: np.random.Generator, translation: float, rotation: float) -> FloatArray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = float(rng.uniform(-rotation, rotation))
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(axis * angle).as_matrix()
    T[:3, 3] = rng.uniform(-translation, translation, size=3)
    return T


def draw_true_frames(
    seed: int,
    perturb: bool,
    T_flange_tcp_nominal: npt.ArrayLike | None = None,
    magnitudes: FramePerturbation | None = None,
) -> TrueFrames:
    """The true frames of the sim cell for ``seed``; deterministic in its arguments.

    Args:
        seed: the sim cell's seed, >= 0.
        perturb: False → exactly nominal frames; True → perturbed as the module docstring says.
        T_flange_tcp_nominal: the cell's nominal tool, shape (4, 4) [m]; default a 0.15 m straight tool.
        magnitudes: the largest perturbations (defaults: :class:`FramePerturbation`).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SimError(f"seed must be an int >= 0, got {seed!r}")
    mag = magnitudes if magnitudes is not None else FramePerturbation()
    if T_flange_tcp_nominal is None:
        tool = np.eye(4)
        tool[2, 3] = 0.15
    else:
        tool = np.array(_check_rigid(T_flange_tcp_nominal, "T_flange_tcp_nominal"))
    cam = np.array(nominal_T_base_camera())
    task = np.array(NOMINAL_T_BASE_TASK, dtype=np.float64)
    fid = np.array(NOMINAL_FIDUCIAL_FLANGE, dtype=np.float64)
    if perturb:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), _STREAM]))
        cam = cam @ _delta(rng, mag.camera_translation, mag.camera_rotation)
        tool = _delta(rng, mag.tool_translation, mag.tool_rotation) @ tool
        task = task @ _delta(rng, mag.task_translation, mag.task_rotation)
        fid = fid + rng.uniform(-mag.fiducial_translation, mag.fiducial_translation, size=3)
    return TrueFrames(
        T_base_camera=cam,
        T_flange_tcp=tool,
        T_base_task=task,
        fiducial_flange=fid,
        seed=int(seed),
        perturbed=bool(perturb),
    )
