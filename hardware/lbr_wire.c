/* hardware._lbr_wire: the fixed-layout CDR codec of the control path (hardware/lbr_codec.py) in C, for the
 * happy case only. Every input it does not take in full — another length or encapsulation, a value outside the
 * LBRState contract, a receive time that is not a finite float, a command that is not 7 finite native float64 —
 * it returns None for, and lbr_codec's Python code then does exactly what it did without this module: decode
 * generically, raise the MessageError naming the field, or convert. So this module never refuses anything and
 * never names an error; it only makes the common case cheap on the control loop's thread, where after the
 * loop's sleep the Python decode costs ~20 µs and the Python encode ~6 µs (cold caches).
 *
 * bind(arm_state, sessions, qualities, frombuffer, new, max_sample_time) -> None
 *     arm_state: hardware.arm.ArmState; sessions / qualities: tuples indexed by the wire value holding the enum
 *     member, or None for a value that is not one; frombuffer: numpy.frombuffer; new: object.__new__;
 *     max_sample_time: the contract's upper bound of sample_time [s] (a constant: ros_messages.MAX_SAMPLE_TIME).
 *     Once only, by lbr_codec at import (RuntimeError after that).
 * decode_state(data, received) -> ArmState | None
 *     data: LBRState CDR bytes (316, little-endian encapsulation 00 01 00 00); received: monotonic time [s].
 *     The ArmState is built as lbr_codec's fast path builds it (its fields set directly, the checks done here):
 *     q and q_commanded read-only float64 arrays of shape (7,) over bytes of their own.
 * encode_command(q) -> bytes | None
 *     q: a C-contiguous native float64 buffer of shape (7,), all finite -> the 60 LBRJointPositionCommand bytes.
 *
 * Layout (lbr_codec's docstring): after the 4-byte header, sample_time f8 @0; int8 session_state @8,
 * connection_quality @9 (six more modes to @16); time_stamp_sec u4 @16, time_stamp_nano_sec u4 @20; five float64[7]
 * arrays @24 (measured joint position first, ipo joint position last, @248); tracking_performance f8 @304.
 * On a big-endian host nothing is taken (every call returns None): the wire is little-endian.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

#define N_JOINTS 7
#define STATE_SIZE 316
#define COMMAND_SIZE 60
#define N_ARRAY_VALUES (5 * N_JOINTS)
#define IPO_FIRST (4 * N_JOINTS) /* the ipo joint position's first value among the arrays */

static PyObject *g_arm_state, *g_sessions, *g_qualities, *g_frombuffer, *g_new;
static double g_max_sample_time = 0.0;
static PyObject *s_q, *s_q_commanded, *s_session_state, *s_connection_quality, *s_sample_time, *s_stamp,
    *s_received;

static int little_endian(void) {
    const uint16_t one = 1;
    unsigned char first;
    memcpy(&first, &one, 1);
    return first == 1;
}

static PyObject *bind(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *arm_state, *sessions, *qualities, *frombuffer, *new_;
    double max_sample_time;
    if (!PyArg_ParseTuple(args, "O!O!O!OOd:bind", &PyType_Type, &arm_state, &PyTuple_Type, &sessions, &PyTuple_Type,
                          &qualities, &frombuffer, &new_, &max_sample_time)) {
        return NULL;
    }
    if (!PyCallable_Check(frombuffer) || !PyCallable_Check(new_)) {
        PyErr_SetString(PyExc_TypeError, "bind: frombuffer and new must be callables");
        return NULL;
    }
    if (g_arm_state != NULL) { /* once: a call in flight uses the bound objects without references of its own */
        PyErr_SetString(PyExc_RuntimeError, "bind: already bound (lbr_codec binds once, at import)");
        return NULL;
    }
    if (!isfinite(max_sample_time) || max_sample_time <= 0.0) {
        PyErr_Format(PyExc_ValueError, "bind: max_sample_time must be finite and > 0 [s], got %R",
                     PyTuple_GET_ITEM(args, 5));
        return NULL;
    }
    Py_INCREF(arm_state);
    Py_INCREF(sessions);
    Py_INCREF(qualities);
    Py_INCREF(frombuffer);
    Py_INCREF(new_);
    g_sessions = sessions;
    g_qualities = qualities;
    g_frombuffer = frombuffer;
    g_new = new_;
    g_arm_state = arm_state; /* last: decode_state takes nothing until it is set */
    g_max_sample_time = max_sample_time;
    Py_RETURN_NONE;
}

/* The enum member for wire value v, or NULL (borrowed; no exception set) when v is not one. */
static PyObject *member(PyObject *table, int v) {
    if (v < 0 || v >= PyTuple_GET_SIZE(table)) {
        return NULL;
    }
    PyObject *m = PyTuple_GET_ITEM(table, v);
    return m == Py_None ? NULL : m;
}

/* A read-only float64 array of shape (7,) holding v (frombuffer over bytes of its own); NULL with an exception. */
static PyObject *joint_array(const double *v) {
    PyObject *raw = PyBytes_FromStringAndSize((const char *)v, N_JOINTS * sizeof(double));
    if (raw == NULL) {
        return NULL;
    }
    PyObject *a = PyObject_CallOneArg(g_frombuffer, raw);
    Py_DECREF(raw);
    return a;
}

static PyObject *decode_state(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "decode_state(data, received) takes 2 arguments, got %zd", nargs);
        return NULL;
    }
    if (g_arm_state == NULL || !little_endian() || !PyBytes_CheckExact(args[0]) || !PyFloat_CheckExact(args[1]) ||
        PyBytes_GET_SIZE(args[0]) != STATE_SIZE) {
        Py_RETURN_NONE;
    }
    const unsigned char *p = (const unsigned char *)PyBytes_AS_STRING(args[0]);
    if (p[0] != 0 || p[1] != 1 || p[2] != 0 || p[3] != 0) {
        Py_RETURN_NONE;
    }
    const unsigned char *b = p + 4;
    double sample_time, tracking, values[N_ARRAY_VALUES];
    uint32_t sec, nanosec;
    memcpy(&sample_time, b, sizeof sample_time);
    const int session = (int8_t)b[8];
    const int quality = (int8_t)b[9];
    memcpy(&sec, b + 16, sizeof sec);
    memcpy(&nanosec, b + 20, sizeof nanosec);
    memcpy(values, b + 24, sizeof values);
    memcpy(&tracking, b + 304, sizeof tracking);
    PyObject *session_member = member(g_sessions, session);
    PyObject *quality_member = member(g_qualities, quality);
    int ok = isfinite(PyFloat_AS_DOUBLE(args[1])) && isfinite(sample_time) && sample_time > 0.0 &&
             sample_time <= g_max_sample_time && isfinite(tracking) && nanosec < 1000000000u &&
             session_member != NULL && quality_member != NULL;
    for (int i = 0; ok && i < N_ARRAY_VALUES; ++i) {
        ok = isfinite(values[i]);
    }
    if (!ok) {
        Py_RETURN_NONE;
    }
    PyObject *state = PyObject_CallOneArg(g_new, g_arm_state);
    if (state == NULL) {
        return NULL;
    }
    PyObject *q = joint_array(values);
    PyObject *q_commanded = q == NULL ? NULL : joint_array(values + IPO_FIRST);
    PyObject *st = q_commanded == NULL ? NULL : PyFloat_FromDouble(sample_time);
    PyObject *stamp = st == NULL ? NULL : PyFloat_FromDouble((double)sec + (double)nanosec * 1e-9);
    const int failed = q == NULL || q_commanded == NULL || st == NULL || stamp == NULL ||
                       PyObject_GenericSetAttr(state, s_q, q) != 0 ||
                       PyObject_GenericSetAttr(state, s_q_commanded, q_commanded) != 0 ||
                       PyObject_GenericSetAttr(state, s_session_state, session_member) != 0 ||
                       PyObject_GenericSetAttr(state, s_connection_quality, quality_member) != 0 ||
                       PyObject_GenericSetAttr(state, s_sample_time, st) != 0 ||
                       PyObject_GenericSetAttr(state, s_stamp, stamp) != 0 ||
                       PyObject_GenericSetAttr(state, s_received, args[1]) != 0;
    Py_XDECREF(q);
    Py_XDECREF(q_commanded);
    Py_XDECREF(st);
    Py_XDECREF(stamp);
    if (failed) {
        Py_DECREF(state);
        return NULL;
    }
    return state;
}

static PyObject *encode_command(PyObject *self, PyObject *arg) {
    (void)self;
    if (!little_endian() || !PyObject_CheckBuffer(arg)) {
        Py_RETURN_NONE;
    }
    Py_buffer view;
    if (PyObject_GetBuffer(arg, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
        PyErr_Clear(); /* not a contiguous buffer: the Python path decides */
        Py_RETURN_NONE;
    }
    double q[N_JOINTS];
    int ok = view.ndim == 1 && view.shape != NULL && view.shape[0] == N_JOINTS && view.itemsize == sizeof(double) &&
             view.format != NULL && (strcmp(view.format, "d") == 0 || strcmp(view.format, "<d") == 0 ||
                                     strcmp(view.format, "=d") == 0);
    if (ok) {
        memcpy(q, view.buf, sizeof q);
        for (int i = 0; ok && i < N_JOINTS; ++i) {
            ok = isfinite(q[i]);
        }
    }
    PyBuffer_Release(&view);
    if (!ok) {
        Py_RETURN_NONE;
    }
    unsigned char out[COMMAND_SIZE] = {0, 1, 0, 0};
    memcpy(out + 4, q, sizeof q);
    return PyBytes_FromStringAndSize((const char *)out, COMMAND_SIZE);
}

static PyMethodDef methods[] = {
    {"bind", bind, METH_VARARGS,
     "bind(arm_state, sessions, qualities, frombuffer, new, max_sample_time): what decode_state builds and "
     "checks against (lbr_codec calls it once)."},
    {"decode_state", (PyCFunction)(void (*)(void))decode_state, METH_FASTCALL,
     "decode_state(data, received) -> ArmState | None: the state of a fixed-layout LBRState within its contract; "
     "None for anything else (the Python path decides)."},
    {"encode_command", encode_command, METH_O,
     "encode_command(q) -> bytes | None: LBRJointPositionCommand CDR bytes of 7 finite native float64 values; "
     "None for anything else (the Python path decides)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_lbr_wire",
    "The control path's fixed-layout LBR CDR codec, happy case only (hardware/lbr_codec.py has the rest).", -1,
    methods,
};

PyMODINIT_FUNC PyInit__lbr_wire(void) {
    s_q = PyUnicode_InternFromString("q");
    s_q_commanded = PyUnicode_InternFromString("q_commanded");
    s_session_state = PyUnicode_InternFromString("session_state");
    s_connection_quality = PyUnicode_InternFromString("connection_quality");
    s_sample_time = PyUnicode_InternFromString("sample_time");
    s_stamp = PyUnicode_InternFromString("stamp");
    s_received = PyUnicode_InternFromString("received");
    if (s_q == NULL || s_q_commanded == NULL || s_session_state == NULL || s_connection_quality == NULL ||
        s_sample_time == NULL || s_stamp == NULL || s_received == NULL) {
        return NULL;
    }
    return PyModule_Create(&module);
}
