"""The arm link over zenoh: lbr_fri_ros2_stack's topics as zenoh-bridge-ros2dds exposes them, CDR-encoded.

Subscribes ``<ns>/state`` (``lbr_fri_idl/msg/LBRState``) and publishes ``<ns>/command/joint_position``
(``lbr_fri_idl/msg/LBRJointPositionCommand``). The same code drives the real cell and the mock KUKA.

Threading: the zenoh callback only decodes and validates the payload (CPU work, no zenoh call, no waiting) and
stores the newest :class:`~hardware.arm.ArmState` under a lock, notifying a condition. Invalid payloads are
counted and the last error kept; they never replace a good state, so a stream of bad states goes stale and the
safety supervisor's state watchdog stops the trial.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import numpy.typing as npt
import zenoh

from hardware.arm import N_JOINTS, ArmState, ConnectionQuality, SessionState
from hardware.device import DeviceContext
from hardware.errors import DeviceTimeoutError, HardwareError, MessageError, NotConnectedError
from hardware.lbr_codec import arm_state_from_cdr, encode_joint_position_command
from hardware.ros_messages import MsgType, decode, validate_lbr_state
from hardware.value_checks import real, safe_repr
from hardware.wire_keys import DEFAULT_NAMESPACE, WireKeys
from hardware.zenoh_link import LatestValue, ZenohLink
from hardware.zenoh_session import ZenohEndpoints

__all__ = ["arm_state_from_lbr_state", "ZenohArm"]


def arm_state_from_lbr_state(msg: Any, received: float) -> ArmState:
    """The :class:`ArmState` of a decoded ``LBRState`` received at local monotonic time ``received`` [s].

    Validates the message first (``MessageError`` on a contract violation).
    """
    validate_lbr_state(msg)
    return ArmState(
        q=np.array(msg.measured_joint_position, dtype=np.float64),
        q_commanded=np.array(msg.commanded_joint_position, dtype=np.float64),
        session_state=SessionState(int(msg.session_state)),
        connection_quality=ConnectionQuality(int(msg.connection_quality)),
        sample_time=float(msg.sample_time),
        stamp=float(msg.time_stamp_sec) + float(msg.time_stamp_nano_sec) * 1e-9,
        received=received,
    )


class ZenohArm(DeviceContext):
    """:class:`~hardware.arm.Arm` over zenoh.

    Args:
        endpoints: session to open on :meth:`connect` (owned: closed on :meth:`disconnect`).
        namespace: robot namespace (``lbr`` → keys ``lbr/state``, ``lbr/command/joint_position``).
        session: an already open session to use instead (not closed on disconnect). Give exactly one of
            ``endpoints`` and ``session``.
        connect_timeout_s: :meth:`connect` waits this long for the first state and raises
            ``DeviceTimeoutError`` (after cleaning up) when none arrives [s]; 0 = do not wait.
    """

    def __init__(
        self,
        endpoints: ZenohEndpoints | None = None,
        namespace: str = DEFAULT_NAMESPACE,
        session: zenoh.Session | None = None,
        connect_timeout_s: float = 2.0,
    ) -> None:
        connect_timeout_s = real("ZenohArm: connect_timeout_s", connect_timeout_s, "s", low=0.0, high=3600.0)
        self._link = ZenohLink("ZenohArm", endpoints, session)
        self.keys = WireKeys(namespace)
        self.connect_timeout_s = float(connect_timeout_s)
        self._publisher: zenoh.Publisher | None = None
        self._latest: LatestValue[ArmState] = LatestValue()
        self._connected = False

    # -- lifecycle -------------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        """Open (or adopt) the session, subscribe the state, declare the command publisher; idempotent."""
        if self._connected:
            return
        try:
            self._link.declare_subscriber(self.keys.state, self._on_state)
            self._publisher = self._link.declare_publisher(
                self.keys.command,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME,
                express=True,
            )
        except HardwareError:
            self._release()
            raise
        self._connected = True
        if self.connect_timeout_s > 0.0:
            try:
                self._wait_first(self.connect_timeout_s)
            except DeviceTimeoutError:
                self.disconnect()
                raise

    def disconnect(self) -> None:
        """Stop listening and publishing; close the session if it is ours. Never raises."""
        self._connected = False
        self._release()

    def _release(self) -> None:
        self._publisher = None
        self._link.release()

    # -- state -----------------------------------------------------------------------------------------
    def _on_state(self, sample: zenoh.Sample) -> None:
        received = time.monotonic()
        try:
            payload = sample.payload.to_bytes()
            state = arm_state_from_cdr(payload, received)  # the fixed layout: a few µs
            if state is None:  # any other valid CDR encoding: the generic decoder
                state = arm_state_from_lbr_state(decode(MsgType.LBR_STATE, payload), received)
        except Exception as e:  # MessageError, ArmState's checks; nothing may escape into zenoh's thread
            self._latest.refuse(str(e))
            return
        self._latest.put(state)

    def _wait_first(self, timeout_s: float) -> ArmState:
        state = self._latest.wait_first(timeout_s)
        if state is None:
            err = self._latest.last_error
            detail = f"; last decode error: {err}" if err else ""
            raise DeviceTimeoutError(
                f"ZenohArm: no valid state on {self.keys.state!r} within {timeout_s:.3f} s "
                f"({self._latest.errors} invalid payloads{detail})"
            )
        return state

    def latest_state(self) -> ArmState | None:
        """The newest valid state, or None before the first one. Never blocks (beyond a short lock)."""
        return self._latest.get()

    def wait_for_state(self, timeout_s: float = 1.0) -> ArmState:
        """Block until a state newer than the current one arrives; ``DeviceTimeoutError`` past timeout_s."""
        if not self._connected:
            raise NotConnectedError("ZenohArm: wait_for_state before connect() or after disconnect()")
        state = self._latest.wait_newer(timeout_s)
        if state is None:
            raise DeviceTimeoutError(f"ZenohArm: no new state on {self.keys.state!r} within {timeout_s:.3f} s")
        return state

    @property
    def decode_errors(self) -> int:
        """Number of state payloads refused (undecodable or outside the LBRState contract)."""
        return self._latest.errors

    @property
    def last_decode_error(self) -> str:
        return self._latest.last_error

    # -- command ---------------------------------------------------------------------------------------
    def send_joint_position(self, q: npt.NDArray[np.float64]) -> None:
        """Publish one joint position setpoint [rad], shape (7,), finite. The caller checked its limits."""
        publisher = self._publisher
        if not self._connected or publisher is None:
            raise NotConnectedError("ZenohArm: send_joint_position before connect() or after disconnect()")
        try:
            qa = np.asarray(q, dtype=np.float64)
        except Exception as e:  # TypeError, ValueError, OverflowError
            raise MessageError(f"joint position command must be 7 numbers [rad], got {safe_repr(q)}") from e
        if qa.shape != (N_JOINTS,):
            raise MessageError(f"joint position command must have shape (7,), got {qa.shape}")
        payload = encode_joint_position_command(qa)  # byte-identical to the generic encoder (tested)
        try:
            publisher.put(payload)
        except Exception as e:  # zenoh.ZError
            raise HardwareError(f"ZenohArm: publishing on {self.keys.command!r} failed: {e}") from e
