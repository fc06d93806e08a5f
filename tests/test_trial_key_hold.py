"""The cautery enable held on a terminal: the held-key rule alone, then the reader on a real pseudo-terminal."""

from __future__ import annotations

import math
import os
import termios
import threading
import time

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from runtime.errors import OperatorInputError
from runtime.trial.key_hold import KeyHold, KeyHoldTiming
from runtime.trial.terminal_hold_key import TerminalHoldKey

GAP, RUN, MIN_GAP = 0.15, 0.1, 0.01


def _auto_repeat(down: float, up: float, delay: float = 0.5, every: float = 0.033) -> list[float]:
    """The key events a terminal sends while a key is held from ``down`` to ``up`` [s]."""
    events, t = [down], down + delay
    while t <= up:
        events.append(t)
        t += every
    return events


def test_a_held_key_holds_after_its_repeats_start_and_releases_within_the_gap() -> None:
    h = KeyHold(KeyHoldTiming(GAP, RUN, MIN_GAP))
    events = _auto_repeat(10.0, 12.0)
    for t in events:
        h.press(t)
    last = events[-1]
    assert h.held(last) and h.held(last + GAP - 1e-9)
    assert not h.held(last + GAP + 1e-6)  # let go: off within the repeat gap
    assert not h.held(last - 1.0)  # a time before the last event is not a hold
    # while the key goes down and the first repeats arrive, it is not held yet
    h2 = KeyHold(KeyHoldTiming(GAP, RUN))
    seen = []
    for t in events:
        h2.press(t)
        seen.append(h2.held(t))
    first_held = events[seen.index(True)]
    assert 10.5 + RUN <= first_held <= 10.5 + RUN + 0.033 + 1e-9


@pytest.mark.parametrize(
    "events",
    [
        [1.0],  # a tap
        [1.0, 1.05],  # a double tap
        [1.0] * 40,  # a pasted burst: one instant
        [1.0, 1.3, 1.6, 1.9],  # slow taps: no auto-repeat
    ],
)
def test_taps_and_bursts_never_hold(events: list[float]) -> None:
    h = KeyHold(KeyHoldTiming(GAP, RUN, MIN_GAP))
    for t in events:
        h.press(t)
        for dt in (0.0, 0.01, 0.05, 0.1, 0.15):
            assert not h.held(t + dt)


def test_a_clock_that_goes_back_or_a_bad_time_forgets_the_hold() -> None:
    for bad in (0.5, float("nan"), float("inf"), True, "2.0"):
        h = KeyHold(KeyHoldTiming(GAP, RUN, MIN_GAP))
        for t in _auto_repeat(0.0, 1.0):
            h.press(t)
        assert h.held(1.0)
        h.press(bad)  # type: ignore[arg-type]
        assert not h.held(1.0) and not h.held(1.01)
    assert not h.held("1.0")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "bad"),
    [
        ("repeat_gap_s", 0.0),
        ("repeat_gap_s", 0.6),
        ("repeat_gap_s", float("nan")),
        ("repeat_gap_s", True),
        ("repeat_gap_s", "0.1"),
        ("min_run_s", -0.1),
        ("min_run_s", 0.0),  # no tap rejection at all
        ("min_run_s", 2.5),
        ("min_gap_s", 0.0),
        ("min_gap_s", 0.05),
        ("min_run_s", float("inf")),
        ("min_run_s", None),
    ],
)
def test_timing_is_validated(field: str, bad: object) -> None:
    with pytest.raises(OperatorInputError, match=f"{field} must be a number of seconds within .* got {bad!r}"):
        KeyHoldTiming(**{field: bad})  # type: ignore[arg-type]


def _backward_run(events: list[float], gap: float, min_gap: float) -> float:
    """The span [s] of the run of events ending at the last one (consecutive gaps within [min_gap, gap]),
    scanning back."""
    i = len(events) - 1
    while i > 0 and min_gap <= events[i] - events[i - 1] <= gap:
        i -= 1
    return events[-1] - events[i]


@settings(max_examples=400, deadline=None)
@given(
    gaps=st.lists(
        st.one_of(st.floats(0.0, 0.012), st.floats(0.0, 0.05), st.floats(0.05, 0.2), st.floats(0.2, 2.0)),
        min_size=0,
        max_size=60,
    ),
    after=st.floats(-0.1, 0.5),
)
@example(gaps=[0.5] + [0.03] * 3, after=0.0)  # the first repeats: a run of 0.09 s is not held yet
@example(gaps=[0.03] * 4, after=0.15)
@example(gaps=[0.005] * 40, after=0.0)  # a paste drained faster than any auto-repeat
def test_property_held_exactly_while_a_long_enough_run_is_fresh(gaps: list[float], after: float) -> None:
    """Property over random event streams: held(now) ⇔ the run of events ending at the last one spans at least
    min_run_s and the last event is at most repeat_gap_s before now — in particular, never held more than
    repeat_gap_s after the last event, and never held from events that came in one instant."""
    h = KeyHold(KeyHoldTiming(GAP, RUN, MIN_GAP))
    events, t = [], 100.0
    h.press(t)
    events.append(t)
    for g in gaps:
        t += g
        h.press(t)
        events.append(t)
    now = events[-1] + after
    expected = _backward_run(events, GAP, MIN_GAP) >= RUN and 0.0 <= now - events[-1] <= GAP
    assert h.held(now) is expected
    if now - events[-1] > GAP or now < events[-1]:
        assert not h.held(now)


# ---------------------------------------------------------------------------------------------- a real terminal


def _hold_key(master: int, seconds: float, every: float = 0.02) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        os.write(master, b" ")
        time.sleep(every)


def _wait_for(pred: object, timeout: float) -> float | None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():  # type: ignore[operator]
            return time.monotonic() - t0
        time.sleep(0.005)
    return None


def test_the_terminal_key_holds_while_it_repeats_and_releases_when_it_stops(pty_pair: tuple[int, int]) -> None:
    master, slave = pty_pair
    before = termios.tcgetattr(slave)
    key = TerminalHoldKey(fd=slave)
    key.start()
    try:
        mode = termios.tcgetattr(slave)
        assert not mode[3] & termios.ICANON and not mode[3] & termios.ECHO  # key by key, no echo
        assert mode[3] & termios.ISIG  # Ctrl-C still interrupts (it is the trial's abort)
        assert not key.held()
        writer = threading.Thread(target=_hold_key, args=(master, 1.0))
        writer.start()
        assert _wait_for(key.held, 0.9) is not None, "a key repeating every 20 ms was never held"
        writer.join()
        released_after = _wait_for(lambda: not key.held(), 2.0)
        assert released_after is not None and released_after <= 0.5, released_after
        assert key.key_events >= 20
        os.write(master, b"x" * 50)  # other keys are not the hold key
        time.sleep(0.2)
        assert not key.held()
    finally:
        key.stop()
    assert termios.tcgetattr(slave) == before  # the terminal is given back as it was
    assert not key.held()


def test_keys_typed_before_the_start_do_not_count(pty_pair: tuple[int, int]) -> None:
    master, slave = pty_pair
    os.write(master, b" " * 30)
    with TerminalHoldKey(fd=slave) as key:
        time.sleep(0.3)
        assert key.key_events == 0
        os.write(master, b" ")
        assert _wait_for(lambda: key.key_events == 1, 2.0) is not None


def test_without_a_terminal_the_key_cannot_be_held() -> None:
    r, w = os.pipe()
    try:
        key = TerminalHoldKey(fd=r)
        with pytest.raises(OperatorInputError, match=f"file descriptor {r} is not a terminal"):
            key.start()
        assert not key.held()
        key.stop()  # harmless
    finally:
        os.close(r)
        os.close(w)


def test_a_terminal_that_closes_leaves_the_key_released() -> None:
    master, slave = os.openpty()
    key = TerminalHoldKey(fd=slave)
    key.start()
    try:
        writer = threading.Thread(target=_hold_key, args=(master, 0.6))
        writer.start()
        assert _wait_for(key.held, 0.6) is not None
        writer.join()
        os.close(master)  # the operator's terminal goes away mid-hold
        assert _wait_for(lambda: key.reader_error != "", 2.0) is not None
        assert not key.held()
    finally:
        key.stop()
        os.close(slave)


@pytest.mark.parametrize("paste", [b" " * 2**20, b"lorem ipsum dolor sit amet " * 40_000])
def test_a_paste_never_holds_the_key(pty_pair: tuple[int, int], paste: bytes) -> None:
    """A paste drains through the terminal's buffer over time, which looked like auto-repeat (a 1 MB paste of
    spaces held the enable 0.57 s, found by review); a read of more than one byte, or another key, breaks the
    run now."""
    master, slave = pty_pair
    with TerminalHoldKey(fd=slave) as key:
        done = threading.Event()

        def paste_it() -> None:
            view = memoryview(paste)
            while view:
                n = os.write(master, view[:4096])
                view = view[n:]
            done.set()

        writer = threading.Thread(target=paste_it, daemon=True)
        writer.start()
        held_at = []
        end = math.inf
        while time.monotonic() < end:  # while the paste drains, and 0.3 s after
            if key.held():
                held_at.append(time.monotonic())
            if end == math.inf and done.is_set():
                end = time.monotonic() + 0.3
            time.sleep(0.001)
        assert key.key_events > 0  # the paste was read
        assert not held_at, f"the paste held the key for {len(held_at)} polls"


def test_ctrl_z_and_ctrl_backslash_are_plain_keys_while_the_key_is_read(pty_pair: tuple[int, int]) -> None:
    """Suspend (Ctrl-Z) would freeze the control loop mid-cut; quit (Ctrl-\\) would kill it with the terminal
    left key by key. Ctrl-C still interrupts (it is the trial's abort)."""
    master, slave = pty_pair
    before = termios.tcgetattr(slave)
    with TerminalHoldKey(fd=slave) as key:
        cc = termios.tcgetattr(slave)[6]
        assert cc[termios.VSUSP] == b"\x00" and cc[termios.VQUIT] == b"\x00"
        assert cc[termios.VINTR] == before[6][termios.VINTR]
        writer = threading.Thread(target=_hold_key, args=(master, 0.6))
        writer.start()
        assert _wait_for(key.held, 0.6) is not None
        writer.join()
        os.write(master, b"\x1a")  # Ctrl-Z: a plain byte now, and not the hold key: the run is broken
        assert _wait_for(lambda: not key.held(), 0.3) is not None
    assert termios.tcgetattr(slave) == before


def test_a_start_that_fails_gives_the_terminal_back(pty_pair: tuple[int, int], monkeypatch: pytest.MonkeyPatch) -> None:
    master, slave = pty_pair
    before = termios.tcgetattr(slave)

    def no_threads(self: threading.Thread) -> None:
        raise RuntimeError("can't start new thread")

    monkeypatch.setattr(threading.Thread, "start", no_threads)
    key = TerminalHoldKey(fd=slave)
    with pytest.raises(OperatorInputError, match="can't start new thread"):
        key.start()
    assert termios.tcgetattr(slave) == before and not key.held()
    key.stop()  # never raises, with nothing started
