# The compiled absolute-deadline sleep (hardware/precise_sleep.c; built by setup.py, optional).

def sleep_until(deadline: float, /) -> tuple[float, float]:
    """Sleep to ``deadline`` on CLOCK_MONOTONIC [s] with the GIL released; returns ``(os_wake, resumed)`` [s]:
    the clock read before the GIL is taken back, and after. Raises TypeError for a deadline that is not a real
    number, ValueError for a non-finite one or one outside [0, 1e12] s, OSError for a failure of
    clock_nanosleep other than EINTR (which resumes the sleep)."""
    ...
