"""The arm link over zenoh: lbr_fri_ros2_stack's topics as zenoh-bridge-ros2dds exposes them, CDR-encoded.

Subscribes ``<ns>/state`` (``lbr_fri_idl/msg/LBRState``) and publishes ``<ns>/command/joint_position``
(``lbr_fri_idl/msg/LBRJointPositionCommand``). The same code drives the real cell and the mock KUKA.

Threading: no Python runs when a state arrives. zenoh's own thread keeps the newest sample in a ring of one
(:data:`STATE_RING_CAPACITY`: a newer sample replaces an unread one), and the reader — the control loop, once
per cycle — takes it in :meth:`ZenohArm.latest_state` with one ``try_recv`` and decodes and validates it on its
own thread. (A zenoh callback would run on a thread of its own at the state's 1 kHz and take the interpreter's
lock from the control loop in the middle of its cycle, every cycle.) A thread that waits for a state
(:meth:`ZenohArm.wait_for_state`) reads the ring itself only when no other thread has read it for two of its
poll intervals: while the control loop streams, the loop alone drains it.

Receive time: the reader does not see when a sample arrived, only that it arrived after the previous read of
the ring (which emptied it). So :attr:`~hardware.arm.ArmState.received` is the time of that previous read —
never later than the arrival: a state can only look older than it is (by one read interval while the loop
reads every cycle; by the whole pause after a pause in reading), and the safety supervisor's state watchdog
errs on the side of stopping. A reader that wants a state that came in after it asked calls
:meth:`ZenohArm.wait_for_state`; the control loop does so before its first cycle.

Invalid payloads are counted (those read: one replaced in the ring by a newer one is never seen) and the last
error kept; they never replace a good state, so a stream of bad states goes stale and the watchdog stops the
trial. A ring that fails to read is reported the same way (and goes stale the same way).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import numpy.typing as npt
import zenoh

from hardware.arm import ArmState, ConnectionQuality, SessionState
from hardware.device import DeviceContext
from hardware.errors import DeviceTimeoutError, HardwareError, NotConnectedError
from hardware.lbr_codec import arm_state_from_cdr, encode_joint_position_command
from hardware.ros_messages import MsgType, decode, validate_lbr_state
from hardware.value_checks import real
from hardware.wire_keys import DEFAULT_NAMESPACE, WireKeys
from hardware.zenoh_link import ZenohLink
from hardware.zenoh_session import ZenohEndpoints

__all__ = ["POLL_INTERVAL_S", "STATE_RING_CAPACITY", "arm_state_from_lbr_state", "ZenohArm"]

STATE_RING_CAPACITY = 1
"""Arm states kept between two reads [samples]: the newest only, taken with one ``try_recv`` (each call releases
and retakes the interpreter's lock, a point where the loop can lose it to another thread)."""

POLL_INTERVAL_S = 0.0005
"""How often a thread waiting for a state reads the ring [s]."""


def arm_state_from_lbr_state(msg: Any, received: float) -> ArmState:
    """The :class:`ArmState` of a decoded ``LBRState`` received at local monotonic time ``received`` [s].

    Validates the message first (``MessageError`` on a contract violation).
    """
    validate_lbr_state(msg)
    return ArmState(
        q=np.array(msg.measured_joint_position, dtype=np.float64),
        q_commanded=np.array(msg.ipo_joint_position, dtype=np.float64),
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
        self._states: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]] | None = None
        # one reader of the ring at a time; readers never wait for it (see _read), connect/disconnect do. The newest
        # state and the refusals are written only by that reader, under this lock, and read without it (one
        # attribute read each): no condition to notify — nobody sleeps on a state here, waiters poll (_wait) —,
        # which on the control loop's thread, with the caches cold after its sleep, cost ~4 µs a cycle.
        self._read_lock = threading.Lock()
        self._state: ArmState | None = None
        self._errors = 0  # payloads refused (undecodable or outside the contract) and failed ring reads
        self._last_error = ""
        self._read_at = 0.0  # monotonic time of the last read of the ring [s] (written under _read_lock)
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
            with self._read_lock:  # a reader of a previous connection must not stamp this ring's samples
                connected_at = time.monotonic()  # before the subscription: whatever it gets arrived after this
                self._read_at = connected_at
                self._states = self._link.declare_polled_subscriber(self.keys.state, STATE_RING_CAPACITY)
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
                self._wait_first(self.connect_timeout_s, connected_at)
            except DeviceTimeoutError:
                self.disconnect()
                raise

    def disconnect(self) -> None:
        """Stop listening and publishing; close the session if it is ours. Never raises."""
        self._connected = False
        self._release()

    def _release(self) -> None:
        self._publisher = None
        with self._read_lock:  # no read is inside the ring when it is undeclared
            self._states = None
        self._link.release()

    # -- state -----------------------------------------------------------------------------------------
    def _read(self) -> None:
        """Take the newest sample from the ring and keep its state when valid, stamped with the previous read's
        time (every sample in the ring arrived after it).

        Never waits and never raises: when another thread is reading the ring this one leaves it (that reader
        stores what it finds); a ring that fails to read is recorded like an invalid payload.
        """
        if not self._read_lock.acquire(blocking=False):
            return
        try:
            states = self._states
            if states is None:
                return
            now = time.monotonic()
            since, self._read_at = self._read_at, now
            try:
                sample = states.try_recv()
            except Exception as e:  # noqa: BLE001 - zenoh.ZError: nothing read; the state goes stale, and says why
                self._refuse(f"reading the state ring failed: {type(e).__name__}: {e}")
                return
            if sample is not None:
                state = self._decode(sample, since)
                if state is not None:
                    self._state = state
        finally:
            self._read_lock.release()

    def _decode(self, sample: zenoh.Sample, received: float) -> ArmState | None:
        """The sample's state, or None (counted, the reason kept) when it is not a valid ``LBRState``."""
        try:
            payload = sample.payload.to_bytes()
            state = arm_state_from_cdr(payload, received)  # the fixed layout: a few µs
            if state is None:  # any other valid CDR encoding: the generic decoder
                state = arm_state_from_lbr_state(decode(MsgType.LBR_STATE, payload), received)
        except Exception as e:  # MessageError, ArmState's checks: refused, never raised into the reader
            self._refuse(str(e))
            return None
        return state

    def _refuse(self, why: str) -> None:
        """Count a refused payload (or a failed read) and keep why; the reader holds ``_read_lock``."""
        self._errors += 1
        self._last_error = why

    def _wait(self, timeout_s: float, after: float) -> ArmState | None:
        """A state received at or after ``after`` (monotonic [s]), or None after ``timeout_s`` [s].

        Reads the ring every :data:`POLL_INTERVAL_S`, unless another thread read it within the last two
        intervals (the control loop, while it streams): then it only looks at what that reader stored.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            if time.monotonic() - self._read_at > 2.0 * POLL_INTERVAL_S:
                self._read()
            state = self._state
            if state is not None and state.received >= after:
                return state
            if time.monotonic() >= deadline:
                return None
            time.sleep(POLL_INTERVAL_S)

    def _wait_first(self, timeout_s: float, connected_at: float) -> ArmState:
        """The first state of this connection (not one kept from a previous one)."""
        state = self._wait(timeout_s, connected_at)
        if state is None:
            err = self._last_error
            detail = f"; last decode error: {err}" if err else ""
            raise DeviceTimeoutError(
                f"ZenohArm: no valid state on {self.keys.state!r} within {timeout_s:.3f} s "
                f"({self._errors} invalid payloads{detail})"
            )
        return state

    def latest_state(self) -> ArmState | None:
        """The newest valid state, or None before the first one. Never waits for another reader (one
        ``try_recv`` and a short lock).

        Reads the ring first; its ``received`` is a lower bound of the arrival time (module docstring).
        """
        self._read()
        return self._state

    def wait_for_state(self, timeout_s: float = 1.0) -> ArmState:
        """Block until a state that arrived after the call is known; ``DeviceTimeoutError`` past timeout_s.

        Its ``received`` is at or after the call (a lower bound of its arrival, module docstring).
        """
        if not self._connected:
            raise NotConnectedError("ZenohArm: wait_for_state before connect() or after disconnect()")
        state = self._wait(timeout_s, time.monotonic())
        if state is None:
            raise DeviceTimeoutError(f"ZenohArm: no new state on {self.keys.state!r} within {timeout_s:.3f} s")
        return state

    @property
    def decode_errors(self) -> int:
        """Number of state payloads refused (undecodable or outside the LBRState contract) and of failed reads of
        the state ring."""
        return self._errors

    @property
    def last_decode_error(self) -> str:
        return self._last_error

    # -- command ---------------------------------------------------------------------------------------
    def send_joint_position(self, q: npt.NDArray[np.float64]) -> None:
        """Publish one joint position setpoint [rad], shape (7,), finite. The caller checked its limits."""
        publisher = self._publisher
        if not self._connected or publisher is None:
            raise NotConnectedError("ZenohArm: send_joint_position before connect() or after disconnect()")
        # checks shape and finiteness (MessageError); byte-identical to the generic encoder (tested)
        payload = encode_joint_position_command(q)
        try:
            publisher.put(payload)
        except Exception as e:  # zenoh.ZError
            raise HardwareError(f"ZenohArm: publishing on {self.keys.command!r} failed: {e}") from e
