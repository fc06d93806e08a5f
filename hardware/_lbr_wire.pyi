# The control path's fixed-layout LBR CDR codec, happy case only (hardware/lbr_wire.c; built by setup.py, optional).
from collections.abc import Callable
from typing import Any

def bind(
    arm_state: type,
    sessions: tuple[object | None, ...],
    qualities: tuple[object | None, ...],
    frombuffer: Callable[..., Any],
    new: Callable[[type], Any],
    max_sample_time: float,
    /,
) -> None:
    """What decode_state builds (``ArmState``) and checks against: the enum members by wire value (None where a
    value is not one), ``numpy.frombuffer``, ``object.__new__``, the contract's largest sample_time [s]."""
    ...

def decode_state(data: object, received: object, /) -> Any:
    """The ArmState of a fixed-layout LBRState CDR payload within its contract received at ``received`` [s] (a
    finite float); None for any other input (the Python path decides)."""
    ...

def encode_command(q: object, /) -> bytes | None:
    """The 60 LBRJointPositionCommand CDR bytes of ``q`` [rad]: a C-contiguous native float64 buffer of shape (7,),
    all finite; None for any other input (the Python path decides)."""
    ...
