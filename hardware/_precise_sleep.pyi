# The compiled absolute-deadline sleep (hardware/precise_sleep.c; built by setup.py, optional).

def sleep_until(deadline: float, /) -> tuple[float, float]:
    """Sleep to ``deadline`` on CLOCK_MONOTONIC [s] with the GIL released; returns ``(os_wake, resumed)`` [s]:
    the clock read before the GIL is taken back, and after. Raises ValueError for a non-finite or negative
    deadline, OSError for a failure of clock_nanosleep other than EINTR."""
    ...
