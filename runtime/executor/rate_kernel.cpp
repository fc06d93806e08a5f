// runtime.executor._rate_kernel: one resolved-rate control step plus the joint acceleration governor, on
// Pinocchio's C++ templates (header-only), for the 1 kHz streaming loop.
//
// The law is ResolvedRateController.step followed by JointAccelerationGovernor.__call__
// (runtime/executor/resolved_rate.py, runtime/executor/executor.py), operation for operation; those Python
// classes stay the reference, and runtime/executor/rate_kernel.py refuses a kernel that does not reproduce
// them (1e-12) on probe steps. Units: joints [rad], tip [m], speeds [rad/s] / [m/s], period dt [s].
//
// The model is rebuilt from a flat description of the Python Pinocchio model (no URDF parsing, nothing
// linked): joints float64 (n, 17) = [type, parent, axis (3), R (9, row-major), t (3)] per joint, type
// 0 = RX, 1 = RY, 2 = RZ, 3 = revolute about `axis`; frame float64 (13,) = [parent joint, R (9), t (3)].

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <cmath>
#include <new>
#include <string>
#include <vector>

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>

namespace {

using Mat6 = Eigen::Matrix<double, 6, 6>;
using Vec6 = Eigen::Matrix<double, 6, 1>;

// A float64 C-contiguous buffer of exactly `count` elements, or a Python error naming `what`.
struct Buffer {
    Py_buffer view{};
    bool held = false;
    ~Buffer() {
        if (held) PyBuffer_Release(&view);
    }
    bool get(PyObject* obj, Py_ssize_t count, const char* what, bool writable = false) {
        int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(obj, &view, flags) != 0) {
            PyErr_Clear();
            PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous%s float64 array of %zd values, got %R", what,
                         writable ? " writable" : "", count, obj);
            return false;
        }
        held = true;
        if (view.format == nullptr || std::string(view.format) != "d" || view.itemsize != 8 ||
            view.len != count * 8) {
            PyErr_Format(PyExc_ValueError, "%s must be float64 with %zd values, got format %s and %zd bytes", what,
                         count, view.format ? view.format : "?", view.len);
            return false;
        }
        return true;
    }
    double* data() const { return static_cast<double*>(view.buf); }
};

struct Kernel {
    pinocchio::Model model;
    pinocchio::Data* data = nullptr;
    pinocchio::FrameIndex fid = 0;
    int n = 0;
    double dt = 0, kp = 0, kr = 0, lam_floor2 = 0, lam_max2 = 0, w0 = 0, rho = 0, null_gain = 0;
    std::vector<double> q_mid, inv_half, band_lo, band_hi, inv_qdot_max, inv_dv;
    // governor state: its last output and the velocity it implied
    std::vector<double> last_out, v;
    // per-step scratch (allocated once): the controller's setpoint, the governor's terms and result
    std::vector<double> q_next, v_prev, dv, v_new, q_out;
    bool has_last = false;
    Eigen::MatrixXd J;
    Eigen::VectorXd q, z, qdot;
};

struct RateKernelObject {
    PyObject_HEAD Kernel* k;
};

bool read_vector(PyObject* obj, int n, const char* what, std::vector<double>& out) {
    Buffer b;
    if (!b.get(obj, n, what)) return false;
    out.assign(b.data(), b.data() + n);
    for (double x : out)
        if (!std::isfinite(x)) {
            PyErr_Format(PyExc_ValueError, "%s must be finite, got %R", what, obj);
            return false;
        }
    return true;
}

pinocchio::SE3 placement(const double* r, const double* t) {
    Eigen::Matrix3d R;
    R << r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8];
    return pinocchio::SE3(R, Eigen::Vector3d(t[0], t[1], t[2]));
}

// Builds the model; false with a Python error on a bad description.
bool build_model(Kernel& k, PyObject* joints_obj, PyObject* frame_obj) {
    Py_buffer view;
    if (PyObject_GetBuffer(joints_obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "joints must be a C-contiguous float64 array of shape (n, 17), got %R",
                     joints_obj);
        return false;
    }
    bool ok = view.format != nullptr && std::string(view.format) == "d" && view.len > 0 && view.len % (17 * 8) == 0;
    std::vector<double> spec;
    if (ok) spec.assign(static_cast<double*>(view.buf), static_cast<double*>(view.buf) + view.len / 8);
    PyBuffer_Release(&view);
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "joints must be float64 with shape (n, 17), n >= 1");
        return false;
    }
    const int n = static_cast<int>(spec.size() / 17);
    for (int i = 0; i < n; ++i) {
        const double* s = &spec[17 * i];
        for (int c = 0; c < 17; ++c)
            if (!std::isfinite(s[c])) {
                PyErr_Format(PyExc_ValueError, "joints[%d] must be finite", i);
                return false;
            }
        if (s[0] != std::floor(s[0]) || s[1] != std::floor(s[1]) || std::abs(s[1]) > 1e6) {
            PyErr_Format(PyExc_ValueError, "joints[%d]: type and parent must be integers", i);
            return false;
        }
        const int type = static_cast<int>(s[0]);
        const int parent = static_cast<int>(s[1]);
        if (parent < 0 || parent > i) {
            PyErr_Format(PyExc_ValueError, "joints[%d]: parent %d must be in [0, %d]", i, parent, i);
            return false;
        }
        const pinocchio::SE3 M = placement(s + 5, s + 14);
        const std::string name = "j" + std::to_string(i + 1);
        switch (type) {
            case 0: k.model.addJoint(parent, pinocchio::JointModelRX(), M, name); break;
            case 1: k.model.addJoint(parent, pinocchio::JointModelRY(), M, name); break;
            case 2: k.model.addJoint(parent, pinocchio::JointModelRZ(), M, name); break;
            case 3: {
                Eigen::Vector3d axis(s[2], s[3], s[4]);
                if (!(std::abs(axis.norm() - 1.0) < 1e-9)) {
                    PyErr_Format(PyExc_ValueError, "joints[%d]: the axis must be a unit vector", i);
                    return false;
                }
                k.model.addJoint(parent, pinocchio::JointModelRevoluteUnaligned(axis), M, name);
                break;
            }
            default:
                PyErr_Format(PyExc_ValueError,
                             "joints[%d]: type %d is not one of 0 (RX), 1 (RY), 2 (RZ), 3 (revolute about an axis)", i,
                             type);
                return false;
        }
    }
    Buffer f;
    if (!f.get(frame_obj, 13, "frame")) return false;
    const double* fs = f.data();
    const int fparent = (std::abs(fs[0]) < 1e6 && fs[0] == std::floor(fs[0])) ? static_cast<int>(fs[0]) : -1;
    if (fparent < 1 || fparent > n) {
        PyErr_Format(PyExc_ValueError, "frame: parent joint %d must be in [1, %d]", fparent, n);
        return false;
    }
    for (int c = 0; c < 13; ++c)
        if (!std::isfinite(fs[c])) {
            PyErr_SetString(PyExc_ValueError, "frame must be finite");
            return false;
        }
    k.fid = k.model.addFrame(pinocchio::Frame("tcp", static_cast<pinocchio::JointIndex>(fparent),
                                              placement(fs + 1, fs + 10), pinocchio::OP_FRAME));
    k.n = n;
    return true;
}

void kernel_dealloc(RateKernelObject* self) {
    if (self->k != nullptr) {
        delete self->k->data;
        delete self->k;
    }
    Py_TYPE(self)->tp_free(reinterpret_cast<PyObject*>(self));
}

PyObject* kernel_new(PyTypeObject* type, PyObject*, PyObject*) {
    auto* self = reinterpret_cast<RateKernelObject*>(type->tp_alloc(type, 0));
    if (self != nullptr) self->k = nullptr;
    return reinterpret_cast<PyObject*>(self);
}

int kernel_init(RateKernelObject* self, PyObject* args, PyObject* kwds) {
    static const char* names[] = {"joints", "frame", "dt", "kp", "kr", "lambda_floor2", "lambda_max2", "w0",
                                  "rho", "null_gain", "q_mid", "inv_half", "band_lo", "band_hi", "inv_qdot_max",
                                  "inv_dv", nullptr};
    PyObject *joints, *frame, *q_mid, *inv_half, *band_lo, *band_hi, *inv_qdot_max, *inv_dv;
    double dt, kp, kr, lf2, lm2, w0, rho, ng;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOddddddddOOOOOO", const_cast<char**>(names), &joints, &frame,
                                     &dt, &kp, &kr, &lf2, &lm2, &w0, &rho, &ng, &q_mid, &inv_half, &band_lo,
                                     &band_hi, &inv_qdot_max, &inv_dv))
        return -1;
    const double scalars[] = {dt, kp, kr, lf2, lm2, w0, rho, ng};
    for (double s : scalars)
        if (!std::isfinite(s)) {
            PyErr_SetString(PyExc_ValueError, "the scalar parameters (dt, gains, damping, w0, rho) must be finite");
            return -1;
        }
    if (!(dt > 0.0)) {
        PyErr_Format(PyExc_ValueError, "dt must be > 0 s, got %R", PyTuple_GET_ITEM(args, 2));
        return -1;
    }
    Kernel* k = new (std::nothrow) Kernel();
    if (k == nullptr) {
        PyErr_NoMemory();
        return -1;
    }
    try {
        if (!build_model(*k, joints, frame)) {
            delete k;
            return -1;
        }
        const int n = k->n;
        if (!read_vector(q_mid, n, "q_mid", k->q_mid) || !read_vector(inv_half, n, "inv_half", k->inv_half) ||
            !read_vector(band_lo, n, "band_lo", k->band_lo) || !read_vector(band_hi, n, "band_hi", k->band_hi) ||
            !read_vector(inv_qdot_max, n, "inv_qdot_max", k->inv_qdot_max) ||
            !read_vector(inv_dv, n, "inv_dv", k->inv_dv)) {
            delete k;
            return -1;
        }
        k->data = new pinocchio::Data(k->model);
        k->dt = dt;
        k->kp = kp;
        k->kr = kr;
        k->lam_floor2 = lf2;
        k->lam_max2 = lm2;
        k->w0 = w0;
        k->rho = rho;
        k->null_gain = ng;
        k->last_out.assign(n, 0.0);
        k->v.assign(n, 0.0);
        for (auto* scratch : {&k->q_next, &k->v_prev, &k->dv, &k->v_new, &k->q_out}) scratch->assign(n, 0.0);
        k->J = Eigen::MatrixXd::Zero(6, n);
        k->q = Eigen::VectorXd::Zero(n);
        k->z = Eigen::VectorXd::Zero(n);
        k->qdot = Eigen::VectorXd::Zero(n);
    } catch (const std::exception& e) {
        delete k->data;
        delete k;
        PyErr_Format(PyExc_ValueError, "pinocchio refused the model description: %s", e.what());
        return -1;
    }
    if (self->k != nullptr) {
        delete self->k->data;
        delete self->k;
    }
    self->k = k;
    return 0;
}

// step(q_cmd, p_ref, v_ref, R_ref, out) -> float
//   q_cmd [rad] (n,), p_ref [m] (3,), v_ref [m/s] (3,), R_ref (3, 3) row-major, out [rad] (n,) written.
//   Returns the commanded position error |p_ref - v_ref dt - p(q_cmd)| [m] (>= 0), or -1.0 when a result is
//   not finite and -2.0 when J Jᵀ + λ² I is singular (out and the governor state are then left unchanged).
PyObject* kernel_step(RateKernelObject* self, PyObject* const* args, Py_ssize_t nargs) {
    Kernel* k = self->k;
    if (k == nullptr) {
        PyErr_SetString(PyExc_RuntimeError, "RateKernel is not initialised");
        return nullptr;
    }
    if (nargs != 5) {
        PyErr_Format(PyExc_TypeError, "step(q_cmd, p_ref, v_ref, R_ref, out) takes 5 arguments, got %zd", nargs);
        return nullptr;
    }
    const int n = k->n;
    Buffer bq, bp, bv, bR, bo;
    if (!bq.get(args[0], n, "q_cmd") || !bp.get(args[1], 3, "p_ref") || !bv.get(args[2], 3, "v_ref") ||
        !bR.get(args[3], 9, "R_ref") || !bo.get(args[4], n, "out", true))
        return nullptr;
    const double* qc = bq.data();
    const double* p = bp.data();
    const double* vr = bv.data();
    const double* r = bR.data();
    double* out = bo.data();
    const double dt = k->dt;

    for (int i = 0; i < n; ++i) k->q[i] = qc[i];
    k->J.setZero();
    pinocchio::computeFrameJacobian(k->model, *k->data, k->q, k->fid, pinocchio::LOCAL_WORLD_ALIGNED, k->J);
    const pinocchio::SE3& M = k->data->oMf[k->fid];
    const Eigen::Vector3d t = M.translation();
    const double ex = p[0] - vr[0] * dt - t[0];
    const double ey = p[1] - vr[1] * dt - t[1];
    const double ez = p[2] - vr[2] * dt - t[2];
    Eigen::Matrix3d Rref;
    Rref << r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8];
    const Eigen::Matrix3d Rerr = Rref * M.rotation().transpose();
    const Eigen::Vector3d er = pinocchio::log3(Rerr);
    Vec6 tw;
    tw << vr[0] + k->kp * ex, vr[1] + k->kp * ey, vr[2] + k->kp * ez, k->kr * er[0], k->kr * er[1], k->kr * er[2];

    Mat6 A = k->J * k->J.transpose();
    // manipulability w = sqrt(det(J Jᵀ)) = product of the Cholesky factor's diagonal (0 when not SPD)
    Eigen::LLT<Mat6> chol(A);
    double w = 0.0;
    if (chol.info() == Eigen::Success) {
        const Mat6& L = chol.matrixLLT();
        w = 1.0;
        for (int i = 0; i < 6; ++i) w *= L(i, i);
    }
    double lam2 = k->lam_floor2;
    if (w < k->w0) {
        const double ratio = w / k->w0;
        lam2 += k->lam_max2 * (1.0 - ratio * ratio);
    }
    A.diagonal().array() += lam2;

    bool outside = false;
    for (int i = 0; i < n; ++i)
        if (!(k->band_lo[i] <= qc[i] && qc[i] <= k->band_hi[i])) {
            outside = true;
            break;
        }
    Eigen::LLT<Mat6> solver(A);
    if (solver.info() != Eigen::Success) return PyFloat_FromDouble(-2.0);
    if (outside) {
        for (int i = 0; i < n; ++i) {
            const double x = (qc[i] - k->q_mid[i]) * k->inv_half[i];
            const double sign = x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0);
            k->z[i] = k->null_gain * sign * std::max(std::abs(x) - k->rho, 0.0);
        }
        const Vec6 rhs = tw - k->J * k->z;
        const Vec6 y = solver.solve(rhs);
        k->qdot = k->J.transpose() * y + k->z;
    } else {
        const Vec6 y = solver.solve(tw);
        k->qdot = k->J.transpose() * y;
    }
    double ratio = 0.0;
    for (int i = 0; i < n; ++i) ratio = std::max(ratio, std::abs(k->qdot[i] * k->inv_qdot_max[i]));
    if (!std::isfinite(ratio)) return PyFloat_FromDouble(-1.0);
    if (ratio > 1.0) k->qdot *= 1.0 / ratio;

    // the governor: bound the change of joint velocity from its own last output
    bool same = k->has_last;
    for (int i = 0; same && i < n; ++i) same = k->last_out[i] == qc[i];
    double rg = 0.0;
    for (int i = 0; i < n; ++i) {
        k->q_next[i] = qc[i] + k->qdot[i] * dt;
        k->v_prev[i] = same ? k->v[i] : 0.0;
        k->dv[i] = (k->q_next[i] - qc[i]) / dt - k->v_prev[i];  // v_des - v_prev
        rg = std::max(rg, std::abs(k->dv[i] * k->inv_dv[i]));
    }
    for (int i = 0; i < n; ++i) {
        if (rg > 1.0) {
            k->v_new[i] = k->v_prev[i] + k->dv[i] / rg;
            k->q_out[i] = qc[i] + k->v_new[i] * dt;
        } else {
            k->v_new[i] = (k->q_next[i] - qc[i]) / dt;
            k->q_out[i] = k->q_next[i];
        }
        if (!std::isfinite(k->q_out[i]) || !std::isfinite(k->v_new[i])) return PyFloat_FromDouble(-1.0);
    }
    // commit only a wholly finite result: out and the governor's memory change together
    for (int i = 0; i < n; ++i) {
        out[i] = k->q_out[i];
        k->last_out[i] = k->q_out[i];
        k->v[i] = k->v_new[i];
    }
    k->has_last = true;
    return PyFloat_FromDouble(std::sqrt(ex * ex + ey * ey + ez * ez));
}

PyObject* kernel_reset(RateKernelObject* self, PyObject*) {
    if (self->k != nullptr) self->k->has_last = false;
    Py_RETURN_NONE;
}

PyObject* kernel_nq(RateKernelObject* self, void*) { return PyLong_FromLong(self->k ? self->k->n : 0); }

PyMethodDef kernel_methods[] = {
    {"step", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(kernel_step)), METH_FASTCALL,
     "step(q_cmd, p_ref, v_ref, R_ref, out) -> position error [m] (>= 0), -1.0 not finite, -2.0 singular"},
    {"reset", reinterpret_cast<PyCFunction>(kernel_reset), METH_NOARGS,
     "forget the governor's last output (the next step starts from rest)"},
    {nullptr, nullptr, 0, nullptr}};

PyGetSetDef kernel_getset[] = {{"nq", reinterpret_cast<getter>(kernel_nq), nullptr, "number of joints", nullptr},
                               {nullptr, nullptr, nullptr, nullptr, nullptr}};

PyTypeObject RateKernelType = {PyVarObject_HEAD_INIT(nullptr, 0)};

PyModuleDef module_def = {PyModuleDef_HEAD_INIT, "_rate_kernel",
                          "The resolved-rate step + joint acceleration governor in C++ (Pinocchio).", -1, nullptr};

}  // namespace

PyMODINIT_FUNC PyInit__rate_kernel(void) {
    RateKernelType.tp_name = "runtime.executor._rate_kernel.RateKernel";
    RateKernelType.tp_basicsize = sizeof(RateKernelObject);
    RateKernelType.tp_flags = Py_TPFLAGS_DEFAULT;
    RateKernelType.tp_doc = "RateKernel(joints, frame, dt, kp, kr, lambda_floor2, lambda_max2, w0, rho, null_gain, "
                            "q_mid, inv_half, band_lo, band_hi, inv_qdot_max, inv_dv)";
    RateKernelType.tp_new = kernel_new;
    RateKernelType.tp_init = reinterpret_cast<initproc>(kernel_init);
    RateKernelType.tp_dealloc = reinterpret_cast<destructor>(kernel_dealloc);
    RateKernelType.tp_methods = kernel_methods;
    RateKernelType.tp_getset = kernel_getset;
    if (PyType_Ready(&RateKernelType) < 0) return nullptr;
    PyObject* m = PyModule_Create(&module_def);
    if (m == nullptr) return nullptr;
    Py_INCREF(&RateKernelType);
    if (PyModule_AddObject(m, "RateKernel", reinterpret_cast<PyObject*>(&RateKernelType)) < 0) {
        Py_DECREF(&RateKernelType);
        Py_DECREF(m);
        return nullptr;
    }
    return m;
}
