"""``cautery sim render``: render one scene of the mock cell to a point cloud (and optionally a picture).

The depth goes through the virtual D405 (``rs.software_device`` + the real driver's post-processing), is
deprojected with a plain pinhole model (no distortion: the virtual D405 has none) and moved to the TASK frame
with the nominal camera pose. The full perception pipeline (cropping, outliers, FPS) is
``runtime.perception``'s business, not this command's. The ground-truth attachment is printed and drawn:
this is a mock-cell tool.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import typer

from hardware.camera import CameraIntrinsics, DepthFrame
from hardware.depth_filters import DepthFilterSettings
from hardware.errors import HardwareError
from runtime.cell_config import CellKind, load_cell_config
from runtime.cli.output_paths import check_output_file
from runtime.cli.seed_options import SIM_SEED_MAX
from runtime.errors import CauteryRuntimeError
from sim_mock.cell_geometry import NOMINAL_INTRINSICS, NOMINAL_T_TASK_CAMERA
from sim_mock.errors import SimError
from sim_mock.scene import Scene, generate_scene
from sim_mock.scene_params import LIFT_HEIGHT_RANGE, STIFFNESS_RANGE, SceneParams
from sim_mock.virtual_d405 import VirtualD405

__all__ = ["render", "deproject_to_task", "scaled_intrinsics"]


def scaled_intrinsics(width: int, height: int) -> CameraIntrinsics:
    """The nominal D405 intrinsics scaled to a ``width`` × ``height`` [px] stream mode."""
    n = NOMINAL_INTRINSICS
    sx, sy = width / n.width, height / n.height
    return CameraIntrinsics(width, height, n.fx * sx, n.fy * sy, n.ppx * sx, n.ppy * sy)


def deproject_to_task(frame: DepthFrame, T_task_camera: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Valid pixels of ``frame`` as points [m] in the task frame, shape (N, 3) (pinhole, no distortion)."""
    intr = frame.intrinsics
    z = frame.depth_m().astype(np.float64)
    v, u = np.nonzero(z > 0)
    zz = z[v, u]
    cam = np.stack([(u - intr.ppx) / intr.fx * zz, (v - intr.ppy) / intr.fy * zz, zz], axis=1)
    return cam @ T_task_camera[:3, :3].T + T_task_camera[:3, 3]


def _write_ply(points: npt.NDArray[np.float64], path: Path) -> None:
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    path.parent.mkdir(parents=True, exist_ok=True)
    if not o3d.io.write_point_cloud(path, cloud, write_ascii=False):
        raise SimError(f"open3d could not write the point cloud to {str(path)!r}")


def _write_png(frame: DepthFrame, points: npt.NDArray[np.float64], scene: Scene, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    att = scene.attachment_task
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    depth = np.where(frame.depth > 0, frame.depth_m(), np.nan)
    im = axes[0].imshow(depth, cmap="viridis")
    axes[0].set_title("depth [m] (virtual D405)")
    fig.colorbar(im, ax=axes[0], fraction=0.03)
    sel = points[:: max(1, len(points) // 40000)]
    sc = axes[1].scatter(sel[:, 0], sel[:, 1], c=sel[:, 2], s=1, cmap="viridis")
    axes[1].plot(att[0], att[1], "rx", ms=12, mew=2, label="true attachment")
    axes[1].set_aspect("equal")
    axes[1].set_xlabel("x task [m]")
    axes[1].set_ylabel("y task [m]")
    axes[1].set_title("cloud, top view (colour: z [m])")
    axes[1].legend(loc="lower right")
    fig.colorbar(sc, ax=axes[1], fraction=0.03)
    band = sel[np.abs(sel[:, 0] - att[0]) < 0.01]
    axes[2].scatter(band[:, 1], band[:, 2], s=1)
    axes[2].plot(att[1], att[2], "rx", ms=12, mew=2)
    axes[2].set_aspect("equal")
    axes[2].set_xlabel("y task [m]")
    axes[2].set_ylabel("z task [m]")
    axes[2].set_title("side profile, |x - x_a| < 1 cm")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def render(
    seed: int | None = typer.Option(
        None, "--seed", min=0, max=SIM_SEED_MAX, help="scene seed (default: the cell's sim.seed; < 2**31)"
    ),
    out: Path = typer.Option(Path("cloud.ply"), "--out", help="PLY file for the task-frame cloud"),
    png: Path | None = typer.Option(None, "--png", help="also draw depth image, top view and side profile"),
    cell: str = typer.Option("sim", "--cell", help="'sim' or a sim cell YAML file"),
    attachment: tuple[float, float] | None = typer.Option(
        None, "--attachment", help="attachment override X Y in metres, task frame"
    ),
    lift_height: float | None = typer.Option(
        None,
        "--lift-height",
        min=LIFT_HEIGHT_RANGE[0],
        max=LIFT_HEIGHT_RANGE[1],
        help="far-edge lift in metres, 0..0.2",
    ),
    stiffness: float | None = typer.Option(
        None,
        "--stiffness",
        min=STIFFNESS_RANGE[0],
        max=STIFFNESS_RANGE[1],
        help="relative tissue stiffness (dimensionless), 0.01..100",
    ),
    noise: float | None = typer.Option(
        None, "--noise", min=0.0, max=0.02, help="depth noise sigma at 0.3 m, in metres, 0..0.02"
    ),
    record: Path | None = typer.Option(None, "--record", help="also record the raw frame to this .db3"),
) -> None:
    """Render a mock-cell scene through the virtual D405 to a task-frame point cloud."""
    check_output_file(out, "--out", (".ply",))
    if png is not None:
        check_output_file(png, "--png", (".png",))
    if record is not None:
        check_output_file(record, "--record", (".db3",))
    try:
        cfg = load_cell_config(cell)
    except CauteryRuntimeError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(code=2) from e
    if cfg.kind is not CellKind.SIM or cfg.sim is None:
        typer.echo(
            f"error: cell {cfg.name!r} is a {cfg.kind.value} cell; 'sim render' needs a sim cell", err=True
        )
        raise typer.Exit(code=2)
    sim = cfg.sim
    try:
        params = SceneParams(
            seed=sim.seed if seed is None else seed,
            tissue_size=sim.tissue_size,
            stiffness=sim.stiffness if stiffness is None else stiffness,
            attachment=attachment if attachment is not None else sim.attachment,
            lift_height=sim.lift_height if lift_height is None else lift_height,
        )
    except SimError as e:  # an option's value (--attachment off the tissue): a usage error, as the others
        typer.echo(f"error: --attachment: {e}" if attachment is not None else f"error: {e}", err=True)
        raise typer.Exit(code=2) from e
    try:
        filters = DepthFilterSettings(**cfg.camera.filters.model_dump())
        scene = generate_scene(params)
        camera = VirtualD405(
            scene,
            NOMINAL_T_TASK_CAMERA,
            scaled_intrinsics(cfg.camera.width, cfg.camera.height),
            noise_std=sim.camera_noise if noise is None else noise,
            seed=params.seed,
            filters=filters,
            record_to=record,
            serial=cfg.camera.serial or "sim-d405",
            fps=cfg.camera.fps,
        )
        with camera:
            frame = camera.read()
        points = deproject_to_task(frame, NOMINAL_T_TASK_CAMERA)
        _write_ply(points, out)
        if png is not None:
            _write_png(frame, points, scene, png)
    except (SimError, HardwareError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(code=1) from e
    a = scene.attachment_task
    typer.echo(f"seed {params.seed}: true attachment (task frame) x={a[0]:.4f} y={a[1]:.4f} z={a[2]:.4f} m")
    typer.echo(f"wrote {len(points)} points to {out}" + (f", picture to {png}" if png is not None else ""))
    if record is not None:
        typer.echo(f"recorded the raw frame to {record}")
