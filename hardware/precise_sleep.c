/* hardware._precise_sleep: sleep to an absolute CLOCK_MONOTONIC deadline with the GIL released, and say when
 * the kernel woke the thread and when it had the GIL back.
 *
 * sleep_until(deadline) -> (os_wake, resumed), all in seconds on CLOCK_MONOTONIC (the clock of time.monotonic
 * and, on Linux, time.perf_counter):
 *   os_wake: read right after clock_nanosleep returns, before the interpreter lock is taken back;
 *   resumed: read once the lock is held again.
 * resumed - os_wake is the time this thread waited for the GIL after the kernel ran it: what another Python
 * thread holding the lock (or preempted while holding it) cost the caller. time.sleep cannot tell the two apart.
 *
 * A deadline in the past returns at once (still releasing and retaking the lock). EINTR (a signal) resumes the
 * sleep to the same absolute deadline; in the main thread Python's signal handlers run first (an exception
 * from one is raised), in any other thread PyErr_CheckSignals does nothing and the sleep just resumes.
 * A deadline that is not a real number raises TypeError; a non-finite one, one below 0 or above 1e12 s
 * (about 31 700 years of uptime) ValueError, naming it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <errno.h>
#include <math.h>
#include <time.h>

/* CLOCK_MONOTONIC [s]; NaN if the clock cannot be read (it always can on Linux: the caller then reports NaN). */
static double now_monotonic(void) {
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts) != 0) {
        return NAN;
    }
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static PyObject *sleep_until(PyObject *self, PyObject *arg) {
    (void)self;
    double deadline = PyFloat_AsDouble(arg);
    if (deadline == -1.0 && PyErr_Occurred()) {
        if (!PyErr_ExceptionMatches(PyExc_TypeError)) {
            return NULL; /* MemoryError, an error raised by the argument's __float__: as it is */
        }
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "sleep_until: deadline must be a real number [s], got %R", arg);
        return NULL;
    }
    if (!isfinite(deadline) || deadline < 0.0 || deadline > 1e12) {
        PyErr_Format(PyExc_ValueError,
                     "sleep_until: deadline must be a finite CLOCK_MONOTONIC time in [0, 1e12] [s], got %R", arg);
        return NULL;
    }
    struct timespec ts;
    double whole = floor(deadline);
    ts.tv_sec = (time_t)whole;
    ts.tv_nsec = (long)((deadline - whole) * 1e9);
    if (ts.tv_nsec >= 1000000000L) {
        ts.tv_sec += 1;
        ts.tv_nsec -= 1000000000L;
    }
    double os_wake;
    for (;;) {
        int rc;
        Py_BEGIN_ALLOW_THREADS
        rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
        os_wake = now_monotonic();
        Py_END_ALLOW_THREADS
        if (rc == 0) {
            break;
        }
        if (rc == EINTR) {
            if (PyErr_CheckSignals() != 0) {
                return NULL;
            }
            continue;
        }
        errno = rc;
        return PyErr_SetFromErrno(PyExc_OSError);
    }
    double resumed = now_monotonic();
    return Py_BuildValue("(dd)", os_wake, resumed);
}

static PyMethodDef methods[] = {
    {"sleep_until", sleep_until, METH_O,
     "sleep_until(deadline) -> (os_wake, resumed): sleep to an absolute CLOCK_MONOTONIC deadline [s] with the GIL "
     "released; os_wake is read before the GIL is taken back, resumed after [s]."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_precise_sleep",
    "Absolute-deadline sleep that reports the kernel's wake time and the GIL wait after it.", -1, methods,
};

PyMODINIT_FUNC PyInit__precise_sleep(void) { return PyModule_Create(&module); }
