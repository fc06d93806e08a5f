"""What the supervisor needs to know about the arm for one check (safety-local: no hardware import)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from safety.errors import SafetyError
from safety.numeric import as_float, real_array, safe_repr

__all__ = ["ArmSnapshot"]


@dataclass(frozen=True)
class ArmSnapshot:
    """The newest arm state as the supervisor sees it.

    Construction checks types and shapes only; the *values* are judged by the supervisor, which turns a
    NaN, a stale time, a non-commanding session state or a poor connection into a violation (so a bad state is
    reported like any other fault instead of raising inside the control loop).

    Attributes:
        q_measured: measured joint positions [rad], shape (n,) (read-only float64 copy).
        session_state: the arm's session state as its integer wire value (FRI: 4 = COMMANDING_ACTIVE).
        received: local monotonic time at which the state arrived [s], or a time before it (a link that cannot
            see the arrival gives a lower bound: the state can look older, never younger).
        connection_quality: the arm's connection quality as its integer wire value (FRI: POOR 0, FAIR 1,
            GOOD 2, EXCELLENT 3); keyword only and required — every snapshot states it.
    """

    q_measured: npt.NDArray[np.float64]
    session_state: int
    received: float
    connection_quality: int = field(kw_only=True)

    def __post_init__(self) -> None:
        q = real_array(self.q_measured)  # text and bools are not numbers (numpy would parse "0.5", True → 1.0)
        if q is None:
            raise SafetyError(f"ArmSnapshot.q_measured must be numeric, got {safe_repr(self.q_measured)}")
        if q.ndim != 1 or q.size == 0:
            raise SafetyError(f"ArmSnapshot.q_measured must be a non-empty vector (n,), got shape {q.shape}")
        q.setflags(write=False)
        object.__setattr__(self, "q_measured", q)
        state = self.session_state
        if isinstance(state, bool) or not isinstance(state, (int, np.integer)):
            raise SafetyError(f"ArmSnapshot.session_state must be an int wire value, got {safe_repr(state)}")
        object.__setattr__(self, "session_state", int(state))
        quality = self.connection_quality
        if isinstance(quality, bool) or not isinstance(quality, (int, np.integer)):
            raise SafetyError(f"ArmSnapshot.connection_quality must be an int wire value, got {safe_repr(quality)}")
        object.__setattr__(self, "connection_quality", int(quality))
        received = self.received
        if isinstance(received, bool) or not isinstance(received, (int, float, np.integer, np.floating)):
            raise SafetyError(f"ArmSnapshot.received must be a real time in seconds, got {safe_repr(received)}")
        # an int too large for a double becomes NaN: a NON_FINITE violation in the supervisor
        object.__setattr__(self, "received", as_float(received))
