"""Vocabulary of the mock cell's wire: ``SimControl.action`` and ``SimEvent.kind`` values, the truth message."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["SimControlAction", "SimEventKind", "SimEventRecord", "sim_truth_msg"]


class SimControlAction(str, Enum):
    """Actions accepted on ``<prefix>/sim/control``.

    REARM: leave a watchdog/rejection/fault stop and start commanding again (the ESU clears its fault too).
    HOME: put the arm back at its home joints (ends commanding; REARM to command again).
    FAULT: simulate a robot-side fault: session IDLE, connection POOR, ESU output off with a fault.
    DEGRADE_LINK: the arm reports connection quality FAIR with the session unchanged (a link that degrades while
        commanding, before the controller leaves COMMANDING_ACTIVE); REARM restores EXCELLENT.
    """

    REARM = "rearm"
    HOME = "home"
    FAULT = "fault"
    DEGRADE_LINK = "degrade_link"


class SimEventKind(str, Enum):
    """Kinds published on ``<prefix>/sim/events``."""

    SESSION_STATE = "session_state"
    COMMAND_REJECTED = "command_rejected"
    WATCHDOG = "watchdog"
    REARMED = "rearmed"
    HOMED = "homed"
    FAULT = "fault"
    LINK_DEGRADED = "link_degraded"
    """The mock KUKA now reports connection quality FAIR (``DEGRADE_LINK``)."""
    CONTROL_REFUSED = "control_refused"
    ESU_OUTPUT = "esu_output"
    ESU_WATCHDOG = "esu_watchdog"
    ESU_COMMAND_REFUSED = "esu_command_refused"
    TRUTH = "truth"
    """The mock unit took a sim truth (the acknowledgement a sim cell waits for before it opens)."""
    TRUTH_REFUSED = "truth_refused"
    """A sim truth message the mock unit could not use (detail: why); it keeps the previous truth."""
    CUT_REGISTERED = "cut_registered"
    CUT_MISSED = "cut_missed"
    """The unit's output went off after an energised burst that did not cut (detail: the burst's
    :meth:`~sim_mock.cut_physics.BurstSummary.describe`; value: its time within the radius [s])."""


@dataclass(frozen=True)
class SimEventRecord:
    """Something a mock node did, to be published as a ``SimEvent`` (value in the unit the detail names)."""

    kind: SimEventKind
    detail: str
    value: float = 0.0


def sim_truth_msg(
    stamp: float,
    attachment_base: npt.ArrayLike,
    T_flange_tcp: npt.ArrayLike,
    cut_radius: float,
    cut_dwell: float,
    seed: int = 0,
) -> Any:
    """The ``cautery_msgs/msg/SimTruth`` the mock ESU judges the cut by (evaluation only, never the runtime's).

    Args:
        stamp: header time [s since the epoch].
        attachment_base: the true attachment point in the base frame [m], shape (3,).
        T_flange_tcp: the true flange → tool tip transform, shape (4, 4).
        cut_radius: the tip must stay within this distance of the attachment [m].
        cut_dwell: ... energised for this long [s].
        seed: the scene seed.
    """
    from scipy.spatial.transform import Rotation

    from hardware.ros_messages import MsgType, header, new

    T = np.asarray(T_flange_tcp, dtype=np.float64)
    a = np.asarray(attachment_base, dtype=np.float64)
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return new(
        MsgType.SIM_TRUTH,
        header=header(stamp, "link_0"),
        attachment_base=new("geometry_msgs/msg/Point", x=float(a[0]), y=float(a[1]), z=float(a[2])),
        flange_tcp=new(
            "geometry_msgs/msg/Pose",
            position=new("geometry_msgs/msg/Point", x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
            orientation=new("geometry_msgs/msg/Quaternion", x=float(x), y=float(y), z=float(z), w=float(w)),
        ),
        cut_radius=float(cut_radius),
        cut_dwell=float(cut_dwell),
        seed=int(seed),
    )
