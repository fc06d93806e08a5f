// safety._check_kernel: the setpoint supervisor's tool kinematics and its fused no-violation pass, compiled.
//
// Two types:
//
// * Kinematics(joints, frame): a serial 1-DoF arm rebuilt on Pinocchio's C++ templates (header-only, nothing
//   linked) from a flat description of the Python Pinocchio model, with one tool frame. Tip position [m] and
//   manipulability sqrt(det(J Jᵀ)) [-] of the 6×n LOCAL_WORLD_ALIGNED frame Jacobian, computed by the same
//   Pinocchio algorithm (computeFrameJacobian) on the same joint types as
//   safety.tool_kinematics.ToolKinematics' Python path.
//   joints: float64 (n, 17), per joint [type, parent, ax, ay, az, R (9, row-major), t (3)]; type 0 = RX,
//   1 = RY, 2 = RZ, 3 = RevoluteUnaligned(axis); parent = parent joint index (0 = universe, joint i has
//   index i + 1); R, t = model.jointPlacements[i + 1]. frame: float64 (13,) = [parent joint, R (9), t (3)] =
//   model.frames[fid].placement.
//
// * FusedCheck(kinematics, joint_bounds, timing, cartesian): safety.fused_check.FusedRunningCheck.joints +
//   .cartesian + the tip / manipulability in one call (running()). The joint expressions are the Python
//   reference's term for term, in the same order, in IEEE double (built with -ffp-contract=off: no fused
//   multiply-add), so v_est and a_fd are bit-identical to it; every test is written "passes only if the
//   comparison holds", so a NaN anywhere gives "don't know" (None). It never says no: the Python reference
//   path decides and describes whenever this returns None.
//
// Arguments are buffers (the buffer protocol): float64 ('d'), C-contiguous, of exactly the documented shape;
// outputs are caller-provided writable buffers. Nothing is allocated per call. Not thread-safe (Pinocchio's
// Data is scratch memory); the GIL is held throughout.

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <cmath>
#include <exception>
#include <limits>
#include <new>
#include <string>
#include <vector>

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>

namespace {

constexpr Py_ssize_t kJointCols = 17;
constexpr Py_ssize_t kFrameLen = 13;
constexpr Py_ssize_t kBoundCols = 12;
constexpr Py_ssize_t kTimingLen = 4;
constexpr Py_ssize_t kCartesianLen = 17;
constexpr double kRotationTol = 1e-9;

// ------------------------------------------------------------------------------------------------ buffers
// A float64 C-contiguous buffer of shape (rows,) (cols < 0) or (rows, cols), or a Python error naming `what`
// and the expected shape: TypeError for an object that is no buffer or not float64, ValueError for a wrong
// shape, a non-contiguous or a read-only (when writable) buffer.
class Buffer {
  public:
    Buffer() = default;
    Buffer(const Buffer&) = delete;
    Buffer& operator=(const Buffer&) = delete;
    ~Buffer() {
        if (held_) PyBuffer_Release(&view_);
    }

    bool get(PyObject* obj, const char* what, Py_ssize_t rows, Py_ssize_t cols, bool writable) {
        char shape[64];
        if (cols < 0)
            PyOS_snprintf(shape, sizeof shape, "(%zd,)", rows);
        else
            PyOS_snprintf(shape, sizeof shape, "(%zd, %zd)", rows, cols);
        const char* kind = writable ? "a writable C-contiguous float64 array" : "a C-contiguous float64 array";
        if (!PyObject_CheckBuffer(obj)) {
            PyErr_Format(PyExc_TypeError, "%s must be %s of shape %s, got %.200s", what, kind, shape,
                         Py_TYPE(obj)->tp_name);
            return false;
        }
        const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(obj, &view_, flags) != 0) {
            PyErr_Clear();
            PyErr_Format(PyExc_ValueError, "%s must be %s of shape %s, got a%s %.200s", what, kind, shape,
                         writable ? " read-only or non-contiguous" : " non-contiguous", Py_TYPE(obj)->tp_name);
            return false;
        }
        held_ = true;
        if (!is_float64()) {
            PyErr_Format(PyExc_TypeError, "%s must be %s of shape %s, got item format '%s' (%zd bytes)", what,
                         kind, shape, view_.format != nullptr ? view_.format : "B", view_.itemsize);
            return false;
        }
        const bool ok = cols < 0 ? (view_.ndim == 1 && view_.shape[0] == rows)
                                 : (view_.ndim == 2 && view_.shape[0] == rows && view_.shape[1] == cols);
        if (!ok) {
            std::string got = "(";
            for (int i = 0; i < view_.ndim; ++i) {
                if (i > 0) got += ", ";
                got += std::to_string(view_.shape[i]);
            }
            got += view_.ndim == 1 ? ",)" : ")";
            PyErr_Format(PyExc_ValueError, "%s must be %s of shape %s, got shape %s", what, kind, shape, got.c_str());
            return false;
        }
        return true;
    }

    // shape of a 2-D float64 buffer whose row count is free (the joint description)
    bool get_rows(PyObject* obj, const char* what, Py_ssize_t cols, Py_ssize_t* rows) {
        if (!PyObject_CheckBuffer(obj)) {
            PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous float64 array of shape (n, %zd), got %.200s",
                         what, cols, Py_TYPE(obj)->tp_name);
            return false;
        }
        if (PyObject_GetBuffer(obj, &view_, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
            PyErr_Clear();
            PyErr_Format(PyExc_ValueError, "%s must be a C-contiguous float64 array of shape (n, %zd)", what, cols);
            return false;
        }
        held_ = true;
        if (!is_float64()) {
            PyErr_Format(PyExc_TypeError, "%s must be a float64 array of shape (n, %zd), got item format '%s'", what,
                         cols, view_.format != nullptr ? view_.format : "B");
            return false;
        }
        if (view_.ndim != 2 || view_.shape[1] != cols || view_.shape[0] < 1) {
            PyErr_Format(PyExc_ValueError, "%s must have shape (n, %zd) with n >= 1, got %d dimension(s)", what, cols,
                         view_.ndim);
            return false;
        }
        *rows = view_.shape[0];
        return true;
    }

    double* data() const { return static_cast<double*>(view_.buf); }

  private:
    bool is_float64() const {
        const char* f = view_.format;
        if (f == nullptr || view_.itemsize != 8) return false;
        if (*f == '@' || *f == '=' || *f == '<') ++f;  // native / standard little-endian (x86-64, aarch64)
        return f[0] == 'd' && f[1] == '\0';
    }

    Py_buffer view_{};
    bool held_ = false;
};

// a double as text for an error message (%R of a temporary float would leak it)
std::string repr(double x) {
    char buf[32];
    PyOS_snprintf(buf, sizeof buf, "%.17g", x);
    return buf;
}

// ----------------------------------------------------------------------------------------------- kinematics
struct Chain {
    pinocchio::Model model;
    pinocchio::Data data;
    pinocchio::FrameIndex fid;
    Eigen::VectorXd q;
    pinocchio::Data::Matrix6x J;
    Py_ssize_t n;

    Chain(const pinocchio::Model& m, pinocchio::FrameIndex frame)
        : model(m), data(m), fid(frame), q(Eigen::VectorXd::Zero(m.nq)), J(6, m.nv), n(m.nq) {
        J.setZero();  // columns outside the frame's support are never written
    }

    void load(const double* qin) {
        for (Py_ssize_t i = 0; i < n; ++i) q[i] = qin[i];
    }

    // tip [m] into p (3 values), as ToolKinematics.tip: forward kinematics, then the frame placement
    void tip(const double* qin, double* p) {
        load(qin);
        pinocchio::forwardKinematics(model, data, q);
        pinocchio::updateFramePlacement(model, data, fid);
        const auto& t = data.oMf[fid].translation();
        p[0] = t[0];
        p[1] = t[1];
        p[2] = t[2];
    }

    // tip [m] into p and sqrt(det(J Jᵀ)) [-]: det > 0 → sqrt, det <= 0 → 0, NaN → NaN
    double tip_and_manipulability(const double* qin, double* p) {
        load(qin);
        pinocchio::computeFrameJacobian(model, data, q, fid, pinocchio::LOCAL_WORLD_ALIGNED, J);
        const auto& t = data.oMf[fid].translation();
        p[0] = t[0];
        p[1] = t[1];
        p[2] = t[2];
        const Eigen::Matrix<double, 6, 6> JJt = J * J.transpose();
        const double det = JJt.allFinite() ? JJt.determinant() : std::numeric_limits<double>::quiet_NaN();
        if (det > 0.0) return std::sqrt(det);
        if (det <= 0.0) return 0.0;
        return std::numeric_limits<double>::quiet_NaN();
    }
};

struct KinematicsObject {
    PyObject_HEAD
    Chain* chain;
};

PyTypeObject* g_kinematics_type = nullptr;

bool integral_in(double x, double lo, double hi) { return std::isfinite(x) && x == std::floor(x) && lo <= x && x <= hi; }

// an SE3 from R (9, row-major) and t (3), checked finite and R a rotation (within 1e-9)
bool read_placement(const double* Rt, const char* what, Py_ssize_t index, pinocchio::SE3* out) {
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) R(r, c) = Rt[3 * r + c];
    for (int i = 0; i < 3; ++i) t[i] = Rt[9 + i];
    if (!R.allFinite() || !t.allFinite()) {
        PyErr_Format(PyExc_ValueError, "%s[%zd]: the placement must be finite", what, index);
        return false;
    }
    const double err = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    const double det = R.determinant();
    if (!(err <= kRotationTol && std::fabs(det - 1.0) <= kRotationTol)) {
        PyErr_Format(PyExc_ValueError,
                     "%s[%zd]: R must be a rotation (max |R^T R - I| <= 1e-9, det R = 1), got %s and det R = %s",
                     what, index, repr(err).c_str(), repr(det).c_str());
        return false;
    }
    *out = pinocchio::SE3(R, t);
    return true;
}

PyObject* kinematics_new(PyTypeObject* type, PyObject* args, PyObject* kwds) {
    static const char* kwlist[] = {"joints", "frame", nullptr};
    PyObject* joints_obj = nullptr;
    PyObject* frame_obj = nullptr;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OO:Kinematics", const_cast<char**>(kwlist), &joints_obj,
                                     &frame_obj))
        return nullptr;
    Buffer jb, fb;
    Py_ssize_t n = 0;
    if (!jb.get_rows(joints_obj, "joints", kJointCols, &n)) return nullptr;
    if (!fb.get(frame_obj, "frame", kFrameLen, -1, false)) return nullptr;
    try {
        pinocchio::Model model;
        for (Py_ssize_t i = 0; i < n; ++i) {
            const double* row = jb.data() + kJointCols * i;
            if (!integral_in(row[0], 0.0, 3.0)) {
                PyErr_Format(PyExc_ValueError,
                             "joints[%zd, 0]: the type must be 0 (RX), 1 (RY), 2 (RZ) or 3 (revolute about the axis), "
                             "got %s",
                             i, repr(row[0]).c_str());
                return nullptr;
            }
            if (!integral_in(row[1], 0.0, static_cast<double>(i))) {
                PyErr_Format(PyExc_ValueError,
                             "joints[%zd, 1]: the parent must be a joint index in [0, %zd] (0 = universe), got %s", i,
                             i, repr(row[1]).c_str());
                return nullptr;
            }
            pinocchio::SE3 M;
            if (!read_placement(row + 5, "joints", i, &M)) return nullptr;
            const auto parent = static_cast<pinocchio::JointIndex>(row[1]);
            const std::string name = "joint_" + std::to_string(i + 1);
            switch (static_cast<int>(row[0])) {
                case 0:
                    model.addJoint(parent, pinocchio::JointModelRX(), M, name);
                    break;
                case 1:
                    model.addJoint(parent, pinocchio::JointModelRY(), M, name);
                    break;
                case 2:
                    model.addJoint(parent, pinocchio::JointModelRZ(), M, name);
                    break;
                default: {
                    const Eigen::Vector3d axis(row[2], row[3], row[4]);
                    if (!axis.allFinite() || !(std::fabs(axis.norm() - 1.0) <= kRotationTol)) {
                        PyErr_Format(PyExc_ValueError, "joints[%zd, 2:5]: the axis must be a unit vector, got norm %s",
                                     i, repr(axis.norm()).c_str());
                        return nullptr;
                    }
                    model.addJoint(parent, pinocchio::JointModelRevoluteUnaligned(axis), M, name);
                }
            }
        }
        const double* f = fb.data();
        if (!integral_in(f[0], 0.0, static_cast<double>(n))) {
            PyErr_Format(PyExc_ValueError, "frame[0]: the parent joint must be in [0, %zd], got %s", n,
                         repr(f[0]).c_str());
            return nullptr;
        }
        pinocchio::SE3 M;
        if (!read_placement(f + 1, "frame", 0, &M)) return nullptr;
        const auto fid = model.addFrame(
            pinocchio::Frame("tool", static_cast<pinocchio::JointIndex>(f[0]), M, pinocchio::OP_FRAME));
        Chain* chain = new Chain(model, fid);
        auto* self = reinterpret_cast<KinematicsObject*>(type->tp_alloc(type, 0));
        if (self == nullptr) {
            delete chain;
            return nullptr;
        }
        self->chain = chain;
        return reinterpret_cast<PyObject*>(self);
    } catch (const std::exception& e) {
        PyErr_Format(PyExc_RuntimeError, "Kinematics: Pinocchio refused the description: %s", e.what());
        return nullptr;
    }
}

void kinematics_dealloc(PyObject* obj) {
    auto* self = reinterpret_cast<KinematicsObject*>(obj);
    delete self->chain;
    self->chain = nullptr;
    PyTypeObject* tp = Py_TYPE(obj);
    tp->tp_free(obj);
    Py_DECREF(tp);
}

bool check_nargs(const char* fn, Py_ssize_t nargs, Py_ssize_t want) {
    if (nargs == want) return true;
    PyErr_Format(PyExc_TypeError, "%s() takes exactly %zd arguments (%zd given)", fn, want, nargs);
    return false;
}

PyObject* kinematics_tip(PyObject* obj, PyObject* const* args, Py_ssize_t nargs) {
    Chain* c = reinterpret_cast<KinematicsObject*>(obj)->chain;
    if (!check_nargs("tip", nargs, 2)) return nullptr;
    Buffer q, p;
    if (!q.get(args[0], "q", c->n, -1, false) || !p.get(args[1], "p_out", 3, -1, true)) return nullptr;
    c->tip(q.data(), p.data());
    Py_RETURN_NONE;
}

PyObject* kinematics_tip_and_manipulability(PyObject* obj, PyObject* const* args, Py_ssize_t nargs) {
    Chain* c = reinterpret_cast<KinematicsObject*>(obj)->chain;
    if (!check_nargs("tip_and_manipulability", nargs, 2)) return nullptr;
    Buffer q, p;
    if (!q.get(args[0], "q", c->n, -1, false) || !p.get(args[1], "p_out", 3, -1, true)) return nullptr;
    return PyFloat_FromDouble(c->tip_and_manipulability(q.data(), p.data()));
}

PyObject* kinematics_nq(PyObject* obj, void*) {
    return PyLong_FromSsize_t(reinterpret_cast<KinematicsObject*>(obj)->chain->n);
}

PyMethodDef kinematics_methods[] = {
    {"tip", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(kinematics_tip)), METH_FASTCALL,
     "tip(q, p_out) -> None: the tool tip [m] at joints q [rad] (float64 (n,)) into p_out (float64 (3,))."},
    {"tip_and_manipulability",
     reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(kinematics_tip_and_manipulability)), METH_FASTCALL,
     "tip_and_manipulability(q, p_out) -> float: the tip [m] into p_out (float64 (3,)) and sqrt(det(J Jᵀ)) [-] of "
     "the 6×n LOCAL_WORLD_ALIGNED tip Jacobian (det <= 0 → 0.0, NaN → NaN) at q [rad] (float64 (n,))."},
    {nullptr, nullptr, 0, nullptr}};

PyGetSetDef kinematics_getset[] = {
    {"nq", kinematics_nq, nullptr, "number of joints", nullptr},
    {nullptr, nullptr, nullptr, nullptr, nullptr}};

PyType_Slot kinematics_slots[] = {
    {Py_tp_new, reinterpret_cast<void*>(kinematics_new)},
    {Py_tp_dealloc, reinterpret_cast<void*>(kinematics_dealloc)},
    {Py_tp_methods, kinematics_methods},
    {Py_tp_getset, kinematics_getset},
    {Py_tp_doc,
     const_cast<char*>("Kinematics(joints, frame): a serial arm's tool tip and manipulability on Pinocchio's C++ "
                       "templates. joints float64 (n, 17) = [type, parent, axis (3), R (9), t (3)] per joint; frame "
                       "float64 (13,) = [parent joint, R (9), t (3)].")},
    {0, nullptr}};

PyType_Spec kinematics_spec = {"safety._check_kernel.Kinematics", sizeof(KinematicsObject), 0, Py_TPFLAGS_DEFAULT,
                               kinematics_slots};

// ---------------------------------------------------------------------------------------------- fused pass
// per joint: (lower, upper, v_max, a_max, max_step, a_stop, 2·j, 2·a_stop, j, v_bound, lo_s, hi_s)
struct JointBound {
    double lo, hi, vmax, amax, step, a_stop, two_j, two_a_stop, jerk, vb, lo_s, hi_s;
};

struct Fused {
    std::vector<JointBound> bounds;
    double dt, dt2, hdt, trk;
    double R[9], t[3], half[3], speed_bound, w_min;
};

struct FusedCheckObject {
    PyObject_HEAD
    KinematicsObject* kin;  // strong reference
    Fused* f;
};

PyObject* fused_new(PyTypeObject* type, PyObject* args, PyObject* kwds) {
    static const char* kwlist[] = {"kinematics", "joint_bounds", "timing", "cartesian", nullptr};
    PyObject* kin_obj = nullptr;
    PyObject* bounds_obj = nullptr;
    PyObject* timing_obj = nullptr;
    PyObject* cart_obj = nullptr;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOO:FusedCheck", const_cast<char**>(kwlist), &kin_obj,
                                     &bounds_obj, &timing_obj, &cart_obj))
        return nullptr;
    if (!PyObject_TypeCheck(kin_obj, g_kinematics_type)) {
        PyErr_Format(PyExc_TypeError, "kinematics must be a safety._check_kernel.Kinematics, got %.200s",
                     Py_TYPE(kin_obj)->tp_name);
        return nullptr;
    }
    auto* kin = reinterpret_cast<KinematicsObject*>(kin_obj);
    const Py_ssize_t n = kin->chain->n;
    Buffer bb, tb, cb;
    if (!bb.get(bounds_obj, "joint_bounds", n, kBoundCols, false) || !tb.get(timing_obj, "timing", kTimingLen, -1, false) ||
        !cb.get(cart_obj, "cartesian", kCartesianLen, -1, false))
        return nullptr;
    const double* tm = tb.data();
    if (!(std::isfinite(tm[0]) && tm[0] > 0.0)) {
        PyErr_Format(PyExc_ValueError, "timing[0] (dt [s]) must be finite and > 0, got %s", repr(tm[0]).c_str());
        return nullptr;
    }
    Fused* f = new (std::nothrow) Fused();
    if (f == nullptr) return PyErr_NoMemory();
    try {
        f->bounds.resize(static_cast<size_t>(n));
    } catch (const std::exception&) {
        delete f;
        return PyErr_NoMemory();
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        const double* r = bb.data() + kBoundCols * i;
        f->bounds[static_cast<size_t>(i)] = JointBound{r[0], r[1], r[2], r[3], r[4],  r[5],
                                                       r[6], r[7], r[8], r[9], r[10], r[11]};
    }
    f->dt = tm[0];
    f->dt2 = tm[1];
    f->hdt = tm[2];
    f->trk = tm[3];
    const double* c = cb.data();
    for (int i = 0; i < 9; ++i) f->R[i] = c[i];
    for (int i = 0; i < 3; ++i) f->t[i] = c[9 + i];
    for (int i = 0; i < 3; ++i) f->half[i] = c[12 + i];
    f->speed_bound = c[15];
    f->w_min = c[16];
    auto* self = reinterpret_cast<FusedCheckObject*>(type->tp_alloc(type, 0));
    if (self == nullptr) {
        delete f;
        return nullptr;
    }
    Py_INCREF(kin_obj);
    self->kin = kin;
    self->f = f;
    return reinterpret_cast<PyObject*>(self);
}

void fused_dealloc(PyObject* obj) {
    auto* self = reinterpret_cast<FusedCheckObject*>(obj);
    delete self->f;
    self->f = nullptr;
    Py_CLEAR(self->kin);
    PyTypeObject* tp = Py_TYPE(obj);
    tp->tp_free(obj);
    Py_DECREF(tp);
}

// FusedRunningCheck.joints, term for term: true when every joint check and the stop bound hold
bool fused_joints(const Fused& F, Py_ssize_t n, const double* q, const double* q1, const double* q2,
                  const double* qm, double* v_est, double* a_fd) {
    const double dt = F.dt, dt2 = F.dt2, hdt = F.hdt, trk = F.trk;
    for (Py_ssize_t i = 0; i < n; ++i) {
        const JointBound& b = F.bounds[static_cast<size_t>(i)];
        const double qi = q[i], q1i = q1[i], q2i = q2[i];
        const double d = qi - q1i;
        const double v = d / dt;                            // check_joint_velocity: (q − q_prev)/dt
        const double a = (qi - 2.0 * q1i + q2i) / dt2;      // check_joint_acceleration
        if (!(b.lo <= qi && qi <= b.hi && -b.vmax <= v && v <= b.vmax && -b.amax <= a && a <= b.amax &&
              -b.step <= d && d <= b.step))
            return false;
        const double ve = v + hdt * a;  // v_est = v_fd + (0.5·dt)·a_fd
        // safety.braking.brake_bound (valid for |a| <= a_stop), term for term
        const double aa = std::fabs(a);
        const double peak = std::fabs(ve) + (a * a) / b.two_j;
        const double excursion = peak * ((aa + b.two_a_stop) / b.jerk + peak / b.a_stop);
        if (!(aa <= b.a_stop && peak <= b.vb && qi - excursion >= b.lo_s && qi + excursion <= b.hi_s)) return false;
        v_est[i] = ve;
        a_fd[i] = a;
    }
    if (qm != nullptr) {
        for (Py_ssize_t i = 0; i < n; ++i) {
            const double e = q1[i] - qm[i];  // check_tracking: |q_cmd_prev − q_meas| <= max_err
            if (!(std::isfinite(qm[i]) && -trk <= e && e <= trk)) return false;
        }
    }
    return true;
}

// FusedRunningCheck.cartesian, term for term
bool fused_cartesian(const Fused& F, const double* p, const double* p1, double w) {
    const double px = p[0], py = p[1], pz = p[2];
    const double dx = px - F.t[0], dy = py - F.t[1], dz = pz - F.t[2];
    for (int r = 0; r < 3; ++r) {
        const double* row = F.R + 3 * r;
        if (!(std::fabs(row[0] * dx + row[1] * dy + row[2] * dz) <= F.half[r])) return false;
    }
    const double ex = px - p1[0], ey = py - p1[1], ez = pz - p1[2];
    if (!(std::sqrt(ex * ex + ey * ey + ez * ez) / F.dt <= F.speed_bound)) return false;
    return w >= F.w_min;  // check_manipulability: ok when w >= w_min
}

PyObject* fused_running(PyObject* obj, PyObject* const* args, Py_ssize_t nargs) {
    auto* self = reinterpret_cast<FusedCheckObject*>(obj);
    Chain* c = self->kin->chain;
    const Py_ssize_t n = c->n;
    if (!check_nargs("running", nargs, 8)) return nullptr;
    Buffer q, q1, q2, qm, p1, ve, af, p;
    if (!q.get(args[0], "q", n, -1, false) || !q1.get(args[1], "q1", n, -1, false) ||
        !q2.get(args[2], "q2", n, -1, false))
        return nullptr;
    const bool tracked = args[3] != Py_None;
    if (tracked && !qm.get(args[3], "q_meas", n, -1, false)) return nullptr;
    if (!p1.get(args[4], "p1", 3, -1, false) || !ve.get(args[5], "v_est", n, -1, true) ||
        !af.get(args[6], "a_fd", n, -1, true) || !p.get(args[7], "p", 3, -1, true))
        return nullptr;
    if (!fused_joints(*self->f, n, q.data(), q1.data(), q2.data(), tracked ? qm.data() : nullptr, ve.data(),
                      af.data()))
        Py_RETURN_NONE;
    const double w = c->tip_and_manipulability(q.data(), p.data());
    if (!fused_cartesian(*self->f, p.data(), p1.data(), w)) Py_RETURN_NONE;
    return PyFloat_FromDouble(w);
}

PyObject* fused_n(PyObject* obj, void*) {
    return PyLong_FromSsize_t(reinterpret_cast<FusedCheckObject*>(obj)->kin->chain->n);
}

PyObject* fused_kinematics(PyObject* obj, void*) {
    PyObject* k = reinterpret_cast<PyObject*>(reinterpret_cast<FusedCheckObject*>(obj)->kin);
    Py_INCREF(k);
    return k;
}

PyMethodDef fused_methods[] = {
    {"running", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(fused_running)), METH_FASTCALL,
     "running(q, q1, q2, q_meas, p1, v_est, a_fd, p) -> float | None: the fused RUNNING pass. q, q1, q2 [rad] "
     "float64 (n,); q_meas [rad] float64 (n,) or None (no tracking check); p1 [m] float64 (3,). Returns the "
     "manipulability w [-] when every check passes (v_est [rad/s], a_fd [rad/s²] (n,) and the tip p [m] (3,) "
     "then written), None for don't know (outputs unspecified)."},
    {nullptr, nullptr, 0, nullptr}};

PyGetSetDef fused_getset[] = {
    {"n", fused_n, nullptr, "number of joints", nullptr},
    {"kinematics", fused_kinematics, nullptr, "the Kinematics the pass computes the tip with", nullptr},
    {nullptr, nullptr, nullptr, nullptr, nullptr}};

PyType_Slot fused_slots[] = {
    {Py_tp_new, reinterpret_cast<void*>(fused_new)},
    {Py_tp_dealloc, reinterpret_cast<void*>(fused_dealloc)},
    {Py_tp_methods, fused_methods},
    {Py_tp_getset, fused_getset},
    {Py_tp_doc,
     const_cast<char*>("FusedCheck(kinematics, joint_bounds, timing, cartesian): FusedRunningCheck.joints + "
                       ".cartesian + the tip in one call. joint_bounds float64 (n, 12) = (lower, upper, v_max, "
                       "a_max, max_step, a_stop, 2·j, 2·a_stop, j, v_bound, lower_slack, upper_slack); timing (4,) "
                       "= (dt, dt·dt, 0.5·dt, max_tracking); cartesian (17,) = (R_box_base (9), t_base_box (3), "
                       "half extents − margin (3), speed bound, w_min).")},
    {0, nullptr}};

PyType_Spec fused_spec = {"safety._check_kernel.FusedCheck", sizeof(FusedCheckObject), 0, Py_TPFLAGS_DEFAULT,
                          fused_slots};

PyModuleDef module_def = {PyModuleDef_HEAD_INIT,
                          "safety._check_kernel",
                          "The setpoint supervisor's tool kinematics and fused no-violation pass (compiled; the "
                          "Python reference is safety.tool_kinematics / safety.fused_check).",
                          -1,
                          nullptr,
                          nullptr,
                          nullptr,
                          nullptr,
                          nullptr};

}  // namespace

PyMODINIT_FUNC PyInit__check_kernel(void) {
    PyObject* m = PyModule_Create(&module_def);
    if (m == nullptr) return nullptr;
    PyObject* kt = PyType_FromSpec(&kinematics_spec);
    if (kt == nullptr || PyModule_AddObject(m, "Kinematics", kt) != 0) {  // steals kt on success
        Py_XDECREF(kt);
        Py_DECREF(m);
        return nullptr;
    }
    Py_INCREF(kt);  // a reference of our own for the type checks of FusedCheck
    g_kinematics_type = reinterpret_cast<PyTypeObject*>(kt);
    PyObject* ft = PyType_FromSpec(&fused_spec);
    if (ft == nullptr || PyModule_AddObject(m, "FusedCheck", ft) != 0) {
        Py_XDECREF(ft);
        Py_DECREF(m);
        return nullptr;
    }
    return m;
}
