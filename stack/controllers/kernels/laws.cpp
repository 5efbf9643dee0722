// Compiled kernels of the control laws: the same arithmetic as the Python bodies in
// stack/controllers/{kinematic,joint,task,cascade}.py, which stay the reference (the tests
// compare the two to 1e-10), done in one call so a control step costs about as much as the
// Pinocchio calls it needs. Optional: without a C++ compiler the package installs without
// this extension and every law runs its Python body (stack/controllers/kernels/__init__.py).
//
// A `Law` is built from the controller's own pinocchio.Model (taken by reference through
// boost.python, as Pinocchio's bindings share their registry) and a dict of parameters
// (gains as matrices by their Python names, the task rows, the posture, the integral's numpy
// array). A controller holds it as its `kernel`; `kernel.compute(t, q, v, ref)` is its step
// on the compiled backend, `ref` the Reference NamedTuple (q, v, a, x, dx, ddx). The integral
// lives in the Python ErrorIntegral's array and is updated in place, so `state["integral"]`
// and the Python law see the same value.
//
// Helpers that exist in both languages carry the Python name: damped_inverse_spd
// (stack.task_space), evaluate and task_error (TaskSpace.evaluate, TaskSpace.error),
// posture_torque (NullSpacePosture.torque); damped_inverse_spd is exported for the tests.

#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>
#include <pinocchio/algorithm/cholesky.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/regressor.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <Eigen/Eigenvalues>
#include <boost/python.hpp>

#include "consistency.hpp"
#include "qp.hpp"

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

namespace bp = boost::python;
using pinocchio::Data;
using pinocchio::Model;
using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;
using CVecMap = Eigen::Map<const Vec>;
using VecMap = Eigen::Map<Vec>;
using CRef = Eigen::Ref<const Vec>;  // the argument type Pinocchio's library is instantiated for

namespace {

enum class Kind {
  KinematicP,
  KinematicPI,
  ComputedTorque,
  PDGravity,
  PIDGravity,
  ResolvedRate,
  TaskFeedForward,
  OperationalSpace,
  TaskPDGravity,
  TaskPIDGravity,
  Backstepping,
  QPComputedTorque,
  QPInverseDynamics,
  AdaptiveComputedTorque
};

// the kernels compiled here: registry name (stack.controllers.registry.LAWS), the law's gains
// by their Python names (Controller.gain_names, in order) and what it reads
struct KernelSpec {
  const char * name;
  Kind kind;
  const char * gains;  // space-separated
  bool task;           // a task-space law (needs frame_id, S or pose)
  bool integral;       // keeps ∫e dt (needs params["integral"])
  bool reads_v;        // uses the measured v (the kinematic laws ignore it, as in Python)
};
const KernelSpec kLaws[] = {
    {"kinematic-p", Kind::KinematicP, "kp", false, false, false},
    {"kinematic-pi", Kind::KinematicPI, "kp ki", false, true, false},
    {"computed-torque", Kind::ComputedTorque, "kp kd", false, false, true},
    {"pd-gravity", Kind::PDGravity, "kp kd", false, false, true},
    {"pid-gravity", Kind::PIDGravity, "kp ki kd", false, true, true},
    {"resolved-rate", Kind::ResolvedRate, "kp", true, false, false},
    {"task-feed-forward", Kind::TaskFeedForward, "", true, false, true},
    {"operational-space", Kind::OperationalSpace, "kp kd", true, false, true},
    {"task-pd-gravity", Kind::TaskPDGravity, "kp kd", true, false, true},
    {"task-pid-gravity", Kind::TaskPIDGravity, "kp ki kd", true, true, true},
    {"backstepping", Kind::Backstepping, "k1 k2", true, false, true},
    {"qp-computed-torque", Kind::QPComputedTorque, "kp kd", false, false, true},
    {"qp-inverse-dynamics", Kind::QPInverseDynamics, "kp kd", true, false, true},
    {"adaptive-computed-torque", Kind::AdaptiveComputedTorque, "lam kd", false, false, true}};

bool is_qp(Kind kind) { return kind == Kind::QPComputedTorque || kind == Kind::QPInverseDynamics; }

std::vector<std::string> split_words(const char * text) {
  std::vector<std::string> words;
  std::istringstream in(text);
  for (std::string w; in >> w;) words.push_back(w);
  return words;
}

enum RefField { RQ = 0, RV, RA, RX, RDX, RDDX };
const char * const kRefNames[] = {"ref.q", "ref.v", "ref.a", "ref.x", "ref.dx", "ref.ddx"};

// stack.errors.InvalidArgument (a ValueError) and ControlFailed, set when the module is imported
PyObject * g_invalid_argument = PyExc_ValueError;
PyObject * g_control_failed = PyExc_RuntimeError;

// stack.errors.ControlFailed(time, cause)
[[noreturn]] void raise_control_failed(double t, const std::string & cause) {
  PyObject * exc = PyObject_CallFunction(g_control_failed, "ds", t, cause.c_str());
  if (exc != nullptr) {
    PyErr_SetObject(g_control_failed, exc);
    Py_DECREF(exc);
  }
  bp::throw_error_already_set();
  throw std::logic_error("unreachable");
}

[[noreturn]] void raise(PyObject * type, const std::string & message) {
  PyErr_SetString(type, message.c_str());
  bp::throw_error_already_set();
  throw std::logic_error("unreachable");
}

// Copies a vector of `size` floats into `dst` (a preallocated VectorXd: the argument type
// Pinocchio's library is instantiated for, so no algorithm is compiled again here).
void read_vector(PyObject * obj, Vec & dst, const char * name) {
  const Eigen::Index size = dst.size();
  if (obj == Py_None) raise(g_invalid_argument, std::string(name) + " is None");
  if (PyArray_CheckExact(obj)) {  // the hot path: a float64 vector, copied as is
    auto * a = reinterpret_cast<PyArrayObject *>(obj);
    if (PyArray_TYPE(a) == NPY_DOUBLE && PyArray_NDIM(a) == 1 && PyArray_DIM(a, 0) == size &&
        PyArray_ISCARRAY_RO(a)) {
      dst = CVecMap(static_cast<const double *>(PyArray_DATA(a)), size);
      return;
    }
  }
  PyObject * arr = PyArray_FROMANY(obj, NPY_DOUBLE, 1, 1, NPY_ARRAY_IN_ARRAY);
  if (arr == nullptr) bp::throw_error_already_set();
  bp::object owner{bp::handle<>(arr)};
  auto * a = reinterpret_cast<PyArrayObject *>(arr);
  if (PyArray_DIM(a, 0) != size)
    raise(g_invalid_argument, std::string(name) + " must have " + std::to_string(size) +
                                " entries, got " + std::to_string(PyArray_DIM(a, 0)));
  dst = CVecMap(static_cast<const double *>(PyArray_DATA(a)), size);
}

bp::object new_vector(Eigen::Index size, double ** data) {
  npy_intp dims[1] = {static_cast<npy_intp>(size)};
  PyObject * arr = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
  if (arr == nullptr) bp::throw_error_already_set();
  *data = static_cast<double *>(PyArray_DATA(reinterpret_cast<PyArrayObject *>(arr)));
  return bp::object(bp::handle<>(arr));
}

Mat to_matrix(const bp::object & obj, Eigen::Index rows, Eigen::Index cols, const char * name) {
  PyObject * arr = PyArray_FROMANY(obj.ptr(), NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY);
  if (arr == nullptr) bp::throw_error_already_set();
  bp::object keep{bp::handle<>(arr)};
  auto * a = reinterpret_cast<PyArrayObject *>(arr);
  if (PyArray_DIM(a, 0) != rows || PyArray_DIM(a, 1) != cols)
    raise(g_invalid_argument, std::string(name) + " must be " + std::to_string(rows) + "x" +
                                std::to_string(cols));
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  return Eigen::Map<const RowMat>(static_cast<const double *>(PyArray_DATA(a)), rows, cols);
}

void symmetrize_from_upper(Mat & M) {
  M.triangularView<Eigen::StrictlyLower>() = M.transpose().triangularView<Eigen::StrictlyLower>();
}

// stack.task_space.damped_inverse_spd: the inverse in the eigenbasis, damped along
// eigen-directions below rcond·w_max.
Mat damped_inverse_spd(const Mat & A, double rcond) {
  Eigen::SelfAdjointEigenSolver<Mat> es(A);
  Vec w = es.eigenvalues();
  const Mat & V = es.eigenvectors();
  const double threshold =
      rcond * std::max(w[w.size() - 1], std::numeric_limits<double>::min());
  for (Eigen::Index i = 0; i < w.size(); ++i) {
    if (w[i] < threshold) {
      const double r = std::max(w[i], 0.0) / threshold;
      w[i] += (1.0 - r * r) * threshold;
    }
  }
  return (V * w.cwiseInverse().asDiagonal()) * V.transpose();
}

class Law {
 public:
  Law(bp::object model_obj, const std::string & name, bp::dict params)
      : model_obj_(model_obj),
        model_(bp::extract<const Model &>(model_obj)()),
        data_(model_),
        nq_(model_.nq),
        nv_(model_.nv),
        spec_(spec_of(name)),
        kind_(spec_.kind) {
    dt_ = bp::extract<double>(params.get("dt", 0.0));
    rcond_ = bp::extract<double>(params.get("rcond", 1e-3));
    if (spec_.task) {
      if (!params.has_key("frame_id")) raise(g_invalid_argument, "law " + name + " needs a task");
      frame_id_ = bp::extract<pinocchio::FrameIndex>(params["frame_id"]);
      if (frame_id_ >= static_cast<pinocchio::FrameIndex>(model_.nframes))
        raise(g_invalid_argument, "frame_id out of range");
      pose_ = bp::extract<bool>(params["pose"]);
      m_ = pose_ ? 6 : bp::len(params["S"]);
      if (!pose_) S_ = to_matrix(params["S"], m_, 3, "S");
    }
    gain_size_ = spec_.task ? m_ : nv_;
    q_.resize(nq_), v_.resize(nv_), zero_v_ = Vec::Zero(nv_), e_q_.resize(nv_);
    ref_buf_[RQ].resize(nq_), ref_buf_[RV].resize(nv_), ref_buf_[RA].resize(nv_);
    ref_buf_[RX].resize(m_), ref_buf_[RDX].resize(m_), ref_buf_[RDDX].resize(m_);
    J6_.setZero(6, nv_), dJ6_.setZero(6, nv_);
    bp::list gains = bp::extract<bp::list>(params["gains"]);
    for (bp::ssize_t i = 0; i < bp::len(gains); ++i)
      set_gain(bp::extract<std::string>(gains[i][0]), gains[i][1]);
    for (const auto & g : split_words(spec_.gains))
      if (gain(g).size() == 0) raise(g_invalid_argument, "law " + name + " needs gain " + g);
    if (params.has_key("integral")) {
      integral_obj_ = params["integral"];
      auto * a = reinterpret_cast<PyArrayObject *>(integral_obj_.ptr());
      if (!PyArray_Check(integral_obj_.ptr()) || PyArray_TYPE(a) != NPY_DOUBLE ||
          PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != gain_size_ || !PyArray_ISCARRAY(a))
        raise(g_invalid_argument, "integral must be a writable contiguous float64 array of " +
                                    std::to_string(gain_size_) + " entries");
      integral_ = static_cast<double *>(PyArray_DATA(a));
    }
    if (spec_.integral && integral_ == nullptr)
      raise(g_invalid_argument, "law " + name + " needs params['integral']");
    if (params.has_key("posture")) {
      bp::object p = params["posture"];
      posture_ = true;
      q_home_.resize(nq_);
      read_vector(bp::object(p["q_home"]).ptr(), q_home_, "q_home");
      kp_n_ = to_matrix(p["kp"], nv_, nv_, "kp_posture");
      kd_n_ = to_matrix(p["kd"], nv_, nv_, "kd_posture");
    }
    if (is_qp(kind_)) read_qp(params);
    if (kind_ == Kind::AdaptiveComputedTorque) read_adaptive(params);
  }

  // gain `name` of this law (its Python name), as an n × n matrix
  void set_gain(const std::string & name, const bp::object & value) {
    // backstepping's k2 acts on the joint-velocity error (Backstepping.gain_size)
    const Eigen::Index n = name == "k2" ? nv_ : gain_size_;
    gain(name) = to_matrix(value, n, n, name.c_str());
  }

  void set_dt(double dt) { dt_ = dt; }
  double last_lyapunov() const { return last_lyapunov_; }
  void set_last_lyapunov(double value) { last_lyapunov_ = value; }

  bp::object compute(double t, bp::object q, bp::object v, bp::object ref) {
    // reading an input may run Python code (an __array__ method) that could call compute
    // again and overwrite this step's buffers: refuse that instead
    if (busy_) raise(g_invalid_argument, "compute re-entered while reading its inputs");
    struct Busy {  // on every exit: not busy, and this step's reference released
      bool & flag;
      bp::object & ref;
      ~Busy() { flag = false, ref = bp::object(); }
    } busy{busy_ = true, ref_};
    read_vector(q.ptr(), q_, "q");
    if (spec_.reads_v) read_vector(v.ptr(), v_, "v");
    ref_ = ref;
    switch (kind_) {
      case Kind::KinematicP: return kinematic(false);
      case Kind::KinematicPI: return kinematic(true);
      case Kind::ComputedTorque: return computed_torque();
      case Kind::PDGravity: return joint_pd_gravity(false);
      case Kind::PIDGravity: return joint_pd_gravity(true);
      case Kind::ResolvedRate: return resolved_rate();
      case Kind::TaskFeedForward: return task_feed_forward();
      case Kind::OperationalSpace: return operational_space();
      case Kind::TaskPDGravity: return task_pd_gravity(false);
      case Kind::TaskPIDGravity: return task_pd_gravity(true);
      case Kind::Backstepping: return backstepping();
      case Kind::QPComputedTorque: return qp_computed_torque(t);
      case Kind::QPInverseDynamics: return qp_inverse_dynamics(t);
      case Kind::AdaptiveComputedTorque: return adaptive_computed_torque();
    }
    raise(PyExc_RuntimeError, "unknown law");
  }

 private:
  Mat & gain(const std::string & name) {
    const std::vector<std::string> valid = split_words(spec_.gains);
    if (std::find(valid.begin(), valid.end(), name) == valid.end()) {
      std::string listed;
      for (const auto & g : valid) listed += (listed.empty() ? "" : ", ") + g;
      raise(g_invalid_argument, std::string("law ") + spec_.name + " has no gain " + name +
                                    "; its gains: " + (listed.empty() ? "none" : listed));
    }
    if (name == "kp") return kp_;
    if (name == "kd") return kd_;
    if (name == "ki") return ki_;
    if (name == "k1") return k1_;
    if (name == "k2") return k2_;
    if (name == "lam") return lam_;
    raise(PyExc_RuntimeError, "law " + std::string(spec_.name) + ": gain " + name +
                                  " has no member here (laws.cpp)");
  }

  static const KernelSpec & spec_of(const std::string & name) {
    std::string valid;
    for (const auto & k : kLaws) {
      if (name == k.name) return k;
      valid += (valid.empty() ? "" : ", ") + std::string(k.name);
    }
    raise(g_invalid_argument, "no compiled law " + name + "; compiled laws: " + valid);
  }

  // the reference field f of this step, read into its buffer: a Reference (a tuple) by
  // index, any other object by attribute, as the Python bodies read it
  const Vec & ref(RefField f) {
    PyObject * r = ref_.ptr();
    if (PyTuple_Check(r) && PyTuple_GET_SIZE(r) == 6) {
      read_vector(PyTuple_GET_ITEM(r, f), ref_buf_[f], kRefNames[f]);
    } else {
      PyObject * field = PyObject_GetAttrString(r, kRefNames[f] + 4);  // "ref.x" → "x"
      if (field == nullptr) {
        PyErr_Clear();
        raise(g_invalid_argument, std::string("ref has no field ") + (kRefNames[f] + 4) +
                                      "; pass a Reference (q, v, a, x, dx, ddx)");
      }
      bp::object owner{bp::handle<>(field)};
      read_vector(field, ref_buf_[f], kRefNames[f]);
    }
    return ref_buf_[f];
  }

  // e = q_d ⊖ q [rad] (in e_q_)
  const Vec & joint_error(const Vec & q, const Vec & q_ref) {
    pinocchio::difference(model_, q, q_ref, e_q_);
    return e_q_;
  }

  // ∫e dt, updated before use as in the report (ErrorIntegral.add)
  VecMap integrate(const Vec & e) {
    VecMap I(integral_, e.size());
    I += e * dt_;
    return I;
  }

  static bp::object out(const Vec & value) {
    double * data;
    bp::object arr = new_vector(value.size(), &data);
    VecMap(data, value.size()) = value;
    return arr;
  }

  // ----------------------------------------------------------------- joint space
  bp::object kinematic(bool with_integral) {
    const Vec & e = joint_error(q_, ref(RQ));
    Vec qdot = ref(RV) + kp_ * e;
    if (with_integral) qdot += ki_ * integrate(e);
    return out(qdot);
  }

  bp::object computed_torque() {
    const Vec & e = joint_error(q_, ref(RQ));
    const Vec a = ref(RA) + kd_ * (ref(RV) - v_) + kp_ * e;
    return out(pinocchio::rnea(model_, data_, CRef(q_), CRef(v_), CRef(a)));
  }

  bp::object joint_pd_gravity(bool with_integral) {
    const Vec & e = joint_error(q_, ref(RQ));
    Vec tau = kp_ * e + kd_ * (ref(RV) - v_);
    if (with_integral) tau += ki_ * integrate(e);
    return out(tau + pinocchio::computeGeneralizedGravity(model_, data_, CRef(q_)));
  }

  // ----------------------------------------------------------------- task space
  struct TaskState {
    Vec x, dx, dJ_v;
    Mat J;
  };

  // stack.task_space.TaskSpace.evaluate
  TaskState evaluate(const Vec & q, const Vec & v) {
    pinocchio::forwardKinematics(model_, data_, CRef(q), CRef(v), CRef(zero_v_));
    J6_.setZero();
    pinocchio::computeFrameJacobian(model_, data_, q, frame_id_,
                                    pinocchio::LOCAL_WORLD_ALIGNED, J6_);
    const pinocchio::SE3 & oMf = pinocchio::updateFramePlacement(model_, data_, frame_id_);
    const pinocchio::Motion acc = pinocchio::getFrameClassicalAcceleration(
        model_, data_, frame_id_, pinocchio::LOCAL_WORLD_ALIGNED);
    TaskState st;
    if (pose_) {
      st.x.resize(6);
      st.x << oMf.translation(), pinocchio::log3(oMf.rotation());
      st.J = J6_;
      st.dJ_v = acc.toVector();
    } else {
      st.x = S_ * oMf.translation();
      st.J = S_ * J6_.topRows<3>();
      st.dJ_v = S_ * acc.linear();
    }
    st.dx = st.J * v;
    return st;
  }

  // stack.task_space.TaskSpace.error: x_d ⊖ x
  Vec task_error(const Vec & x_ref, const Vec & x) const {
    if (!pose_) return x_ref - x;
    Vec e(6);
    const Eigen::Matrix3d R_err = pinocchio::exp3(Eigen::Vector3d(x_ref.tail<3>())) *
                                  pinocchio::exp3(Eigen::Vector3d(x.tail<3>())).transpose();
    e << x_ref.head<3>() - x.head<3>(), pinocchio::log3(R_err);
    return e;
  }

  // M⁻¹ by Pinocchio's sparse Cholesky of M (the Python laws use the ABA-based
  // computeMinverse, which the library does not instantiate for a q argument: same M⁻¹ to
  // rounding, and this one costs no extra compile time)
  const Mat & minverse(const Vec & q) {
    mass_matrix(q);
    pinocchio::cholesky::decompose(model_, data_);
    Minv_.resize(nv_, nv_);
    pinocchio::cholesky::computeMinv(model_, data_, Minv_);
    return Minv_;
  }

  const Mat & mass_matrix(const Vec & q) {
    M_ = pinocchio::crba(model_, data_, CRef(q));
    symmetrize_from_upper(M_);
    return M_;
  }

  // NullSpacePosture.torque with J̄ᵀ = (M⁻¹Jᵀ Λ)ᵀ; after minverse(q_) this step, so M_ is M(q)
  Vec posture_torque(const Mat & J, const Mat & Lambda, const Mat & Minv_Jt) {
    const Mat Jbar_T = (Minv_Jt * Lambda).transpose();
    const Mat & M = M_;
    Vec e(nv_);
    pinocchio::difference(model_, q_, q_home_, e);
    const Vec tau0 = M * (kp_n_ * e - kd_n_ * v_);
    return tau0 - J.transpose() * (Jbar_T * tau0);
  }

  Vec posture_torque(const Mat & J) {
    const Mat Minv_Jt = minverse(q_) * J.transpose();
    const Mat Lambda = damped_inverse_spd(J * Minv_Jt, rcond_);
    return posture_torque(J, Lambda, Minv_Jt);
  }

  bp::object resolved_rate() {
    const TaskState st = evaluate(q_, zero_v_);
    const Mat J_pinv = st.J.transpose() * damped_inverse_spd(st.J * st.J.transpose(), rcond_);
    return out(J_pinv * (ref(RDX) + kp_ * task_error(ref(RX), st.x)));
  }

  bp::object task_feed_forward() {
    const Vec & q_d = ref(RQ);
    const Vec & v_d = ref(RV);
    const TaskState st = evaluate(q_d, v_d);
    const Mat Minv_Jt = minverse(q_d) * st.J.transpose();
    const Mat Lambda = damped_inverse_spd(st.J * Minv_Jt, rcond_);
    const Vec & n = pinocchio::nonLinearEffects(model_, data_, CRef(q_d), CRef(v_d));
    return out(st.J.transpose() * (Lambda * (ref(RDDX) - st.dJ_v)) + n);
  }

  bp::object operational_space() {
    const TaskState st = evaluate(q_, v_);
    const Mat Minv_Jt = minverse(q_) * st.J.transpose();
    const Mat Lambda = damped_inverse_spd(st.J * Minv_Jt, rcond_);
    const Vec n = pinocchio::nonLinearEffects(model_, data_, CRef(q_), CRef(v_));
    const Vec a_x =
        ref(RDDX) + kd_ * (ref(RDX) - st.dx) + kp_ * task_error(ref(RX), st.x) - st.dJ_v;
    Vec tau = st.J.transpose() * (Lambda * a_x) + n;
    if (posture_) tau += posture_torque(st.J, Lambda, Minv_Jt);
    return out(tau);
  }

  bp::object task_pd_gravity(bool with_integral) {
    const TaskState st = evaluate(q_, v_);
    const Vec e = task_error(ref(RX), st.x);
    Vec F = kp_ * e + kd_ * (ref(RDX) - st.dx);
    if (with_integral) F += ki_ * integrate(e);
    const Vec & g = pinocchio::computeGeneralizedGravity(model_, data_, CRef(q_));
    Vec tau = st.J.transpose() * F + g;
    if (posture_) tau += posture_torque(st.J);
    return out(tau);
  }

  // stack.controllers.cascade.Backstepping.compute (derivation there)
  bp::object backstepping() {
    const Vec & dx_d = ref(RDX);
    const TaskState st = evaluate(q_, v_);
    pinocchio::computeJointJacobiansTimeVariation(model_, data_, CRef(q_), CRef(v_));
    dJ6_.setZero();
    pinocchio::getFrameJacobianTimeVariation(model_, data_, frame_id_,
                                             pinocchio::LOCAL_WORLD_ALIGNED, dJ6_);
    const Mat dJ = pose_ ? Mat(dJ6_) : Mat(S_ * dJ6_.topRows<3>());
    const Mat & J = st.J;
    const Mat JJt_inv = damped_inverse_spd(J * J.transpose(), rcond_);
    const Mat J_pinv = J.transpose() * JJt_inv;
    const Vec e1 = -task_error(ref(RX), st.x);
    const Vec w = dx_d - k1_ * e1;
    const Vec e2 = v_ - J_pinv * w;
    const Vec w_dot = ref(RDDX) - k1_ * (st.dx - dx_d);
    const Mat N = Mat::Identity(nv_, nv_) - J_pinv * J;
    const Mat dJ_pinv = -J_pinv * dJ * J_pinv + N * dJ.transpose() * JJt_inv;
    const Vec alpha_dot = J_pinv * w_dot + dJ_pinv * w;
    const Mat & M = mass_matrix(q_);
    const Vec n = pinocchio::nonLinearEffects(model_, data_, CRef(q_), CRef(v_));
    last_lyapunov_ = 0.5 * (e1.squaredNorm() + e2.squaredNorm());
    return out(n + M * (alpha_dot - J.transpose() * e1 - k2_ * e2));
  }

  // ----------------------------------------------------------------- adaptive
  // stack.controllers.adaptive.AdaptiveComputedTorque.compute (derivation there)
  void read_adaptive(const bp::dict & params) {
    if (!params.has_key("theta") || !params.has_key("gamma"))
      raise(g_invalid_argument, "law adaptive-computed-torque needs params['theta'] and "
                                "params['gamma']");
    theta_obj_ = params["theta"];
    auto * a = reinterpret_cast<PyArrayObject *>(theta_obj_.ptr());
    n_theta_ = 10 * (model_.njoints - 1);
    if (!PyArray_Check(theta_obj_.ptr()) || PyArray_TYPE(a) != NPY_DOUBLE ||
        PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != n_theta_ || !PyArray_ISCARRAY(a))
      raise(g_invalid_argument, "theta must be a writable contiguous float64 array of " +
                                  std::to_string(n_theta_) + " entries");
    theta_ = static_cast<double *>(PyArray_DATA(a));
    set_gamma(params["gamma"]);
    set_projection(params.has_key("projection") ? bp::object(params["projection"]) : bp::object());
  }

 public:
  // Γ: a number (times the identity) or a matrix, one row per parameter
  void set_gamma(const bp::object & value) {
    bp::extract<double> scalar(value);
    if (scalar.check()) {
      gamma_scalar_ = scalar(), gamma_matrix_.resize(0, 0);
      return;
    }
    gamma_matrix_ = to_matrix(value, n_theta_, n_theta_, "gamma");
  }

  // the projection onto consistent parameters: None (none), or a dict of Γ' (its metric's
  // inverse, G), the pseudo-inertia basis (10, 4, 4), stop, rounds and the layer δ
  void set_projection(const bp::object & value) {
    projection_.reset();
    if (value.is_none()) return;
    auto proj = std::make_unique<stack_consistency::ConsistentProjection>();
    proj->G = to_matrix(value["G"], n_theta_, n_theta_, "projection G");
    const Mat basis = to_matrix(bp::object(value["basis"]).attr("reshape")(40, 4), 40, 4,
                                "projection basis");
    for (int k = 0; k < 10; ++k) proj->E[k] = basis.middleRows(4 * k, 4);
    proj->stop = bp::extract<double>(value["stop"]);
    proj->rounds = bp::extract<int>(value["rounds"]);
    proj->layer = bp::extract<double>(value["layer"]);
    projection_ = std::move(proj);
  }

  // the projection's counts since the last clear: steps projected, most rounds, capped steps
  bp::tuple projection_record() const {
    if (!projection_) return bp::make_tuple(0, 0, 0);
    return bp::make_tuple(projection_->active_steps, projection_->rounds_max,
                          projection_->capped_steps);
  }

  // θ̂ after every step since the last clear, as an (N, p) array
  bp::object history() const {
    const auto rows = n_theta_ ? history_.size() / n_theta_ : 0;
    npy_intp dims[2] = {static_cast<npy_intp>(rows), static_cast<npy_intp>(n_theta_)};
    PyObject * arr = PyArray_SimpleNew(2, dims, NPY_DOUBLE);
    if (arr == nullptr) bp::throw_error_already_set();
    std::copy(history_.begin(), history_.end(),
              static_cast<double *>(PyArray_DATA(reinterpret_cast<PyArrayObject *>(arr))));
    return bp::object(bp::handle<>(arr));
  }
  void clear_history() {
    history_.clear();
    if (projection_) projection_->reset();
  }

 private:
  bp::object adaptive_computed_torque() {
    static const double kSqrt8Inv = 1.0 / std::sqrt(8.0);
    AdaptiveBuffers & b = adaptive_;
    const Vec & e = joint_error(q_, ref(RQ));
    b.v_r = ref(RV) + lam_ * e;
    b.a_r = ref(RA) + lam_ * (ref(RV) - v_);
    b.s = b.v_r - v_;  // = ė + Λe
    // Y = 2 Y_p(q, w₊, a_r) − Y_p(q, w₋, a_r), w₊ = (v + v_r)/(2√2), w₋ = (v − v_r)/2 = −s/2
    b.w_plus = (v_ + b.v_r) * kSqrt8Inv;
    b.w_minus = -0.5 * b.s;
    VecMap theta(theta_, n_theta_);
    b.step.resize(n_theta_);
    b.tau = regressor_products(b.w_plus, b.w_minus, b.a_r, theta, b.step);
    b.tau.noalias() += kd_ * b.s;
    if (gamma_matrix_.rows())
      theta.noalias() += dt_ * (gamma_matrix_ * b.step);
    else
      theta += dt_ * (gamma_scalar_ * b.step);
    if (projection_) (*projection_)(theta);
    history_.insert(history_.end(), theta_, theta_ + n_theta_);
    return out(b.tau);
  }

  // Y θ and Yᵀ s (returned in `step`) without forming Y, in one pass over the bodies where
  // computeJointTorqueRegressor walks from every body to the root. Pinocchio's regressor is
  // Y_p = [S_jᵀ ʲX_i* B_i] over j ⪯ i, B_i = bodyRegressor(v_i, a_i) at body i's velocity and
  // acceleration (gravity included) under (q, w, a). So
  //   Y_p θ = the rnea backward pass of the body wrenches f_i = B_i θ_i, and
  //   Y_pᵀ s = [B_iᵀ V_i(s)] per body, V_i(s) = Σ_j ⁱX_j S_j s_j body i's velocity under s
  // (virtual power). Here B_i = 2 B_i(w₊) − B_i(w₋) for the polarised Y, and V_i(s) =
  // −2 V_i(w₋), as w₋ = −s/2. Pinocchio's own passes do the kinematics (its regressor's forward
  // step) and the wrench sums (rnea's backward step); tests compare the result with the
  // Python body's explicit Y.
  const Vec & regressor_products(const Vec & w_plus, const Vec & w_minus, const Vec & a_r,
                                 const VecMap & theta, Vec & step) {
    using Pass1 = pinocchio::JointTorqueRegressorForwardStep<double, 0,
                                                             pinocchio::JointCollectionDefaultTpl,
                                                             Vec, Vec, Vec>;
    using Pass2 = pinocchio::impl::RneaBackwardStep<double, 0,
                                                    pinocchio::JointCollectionDefaultTpl>;
    const auto n = static_cast<pinocchio::JointIndex>(model_.njoints);
    data_.v[0].setZero();
    data_.a_gf[0] = -model_.gravity;
    {
      Pass1::ArgsType args(model_, data_, q_, w_minus, a_r);
      for (pinocchio::JointIndex i = 1; i < n; ++i)
        Pass1::run(model_.joints[i], data_.joints[i], args);
    }
    v_minus_.assign(data_.v.begin(), data_.v.end());
    a_minus_.assign(data_.a_gf.begin(), data_.a_gf.end());
    {
      Pass1::ArgsType args(model_, data_, q_, w_plus, a_r);
      for (pinocchio::JointIndex i = 1; i < n; ++i)
        Pass1::run(model_.joints[i], data_.joints[i], args);
    }
    Eigen::Matrix<double, 6, 10> B;
    for (pinocchio::JointIndex i = 1; i < n; ++i) {
      B = 2.0 * pinocchio::bodyRegressor(data_.v[i], data_.a_gf[i]) -
          pinocchio::bodyRegressor(v_minus_[i], a_minus_[i]);
      const auto col = 10 * static_cast<Eigen::Index>(i - 1);
      data_.f[i].toVector().noalias() = B * theta.segment<10>(col);
      step.segment<10>(col).noalias() = -2.0 * (B.transpose() * v_minus_[i].toVector());
    }
    data_.tau.setZero();
    Pass2::ArgsType args(model_, data_);
    for (pinocchio::JointIndex i = n - 1; i > 0; --i)
      Pass2::run(model_.joints[i], data_.joints[i], args);
    return data_.tau;
  }

  // ----------------------------------------------------------------- QP laws
  // (stack.controllers.qp: the same QPs, settings and record; the docstring there derives them)
  void read_qp(const bp::dict & params) {
    if (!params.has_key("limits") || !params.has_key("qp"))
      raise(g_invalid_argument, std::string("law ") + spec_.name + " needs params['limits'] and "
                                                                   "params['qp']");
    bp::object lim = params["limits"];
    Vec * fields[] = {&bounds_.q_min, &bounds_.q_max, &bounds_.v_max, &bounds_.a_max, &tau_max_};
    const char * names[] = {"q_min", "q_max", "v_max", "a_max", "tau_max"};
    for (int i = 0; i < 5; ++i) {
      fields[i]->resize(nv_);
      read_vector(bp::object(lim[names[i]]).ptr(), *fields[i], names[i]);
    }
    bp::object s = params["qp"];
    qp_settings_.eps_abs = bp::extract<double>(s["eps_abs"]);
    qp_settings_.eps_primal_inf = bp::extract<double>(s["eps_primal_inf"]);
    qp_settings_.rho = bp::extract<double>(s["rho"]);
    qp_settings_.max_iter = bp::extract<long>(s["max_iter"]);
    qp_settings_.max_iter_in = bp::extract<long>(s["max_iter_in"]);
    w_slack_ = bp::extract<double>(s["w_slack"]);
    w_slack_quadratic_ = bp::extract<double>(s["w_slack_quadratic"]);
    regularisation_ = bp::extract<double>(s["regularisation"]);
    posture_weight_ = bp::extract<double>(s["posture_weight"]);
    active_tol_ = bp::extract<double>(s["active_tol"]);
    if (kind_ == Kind::QPInverseDynamics && !posture_)
      raise(g_invalid_argument, "law qp-inverse-dynamics needs params['posture']");
    qp_ = std::make_unique<stack_qp::DenseQP>(nv_, nv_, qp_settings_);
    relaxed_ = std::make_unique<stack_qp::DenseQP>(2 * nv_, 3 * nv_, qp_settings_);
    box_ = std::make_unique<stack_qp::DenseQP>(nv_, nv_, qp_settings_);
  }

 public:
  // the QP laws' per-step record as an (N, 4) array: status, iterations, active, solve_us
  bp::object record() const {
    npy_intp dims[2] = {static_cast<npy_intp>(record_.size()), 4};
    PyObject * arr = PyArray_SimpleNew(2, dims, NPY_DOUBLE);
    if (arr == nullptr) bp::throw_error_already_set();
    auto * data = static_cast<double *>(PyArray_DATA(reinterpret_cast<PyArrayObject *>(arr)));
    for (const auto & row : record_) data = std::copy(row.begin(), row.end(), data);
    return bp::object(bp::handle<>(arr));
  }
  // a new run: the record cleared and ProxQP's problems new (QPLaw.reset)
  void reset_qp() {
    record_.clear();
    qp_ = std::make_unique<stack_qp::DenseQP>(nv_, nv_, qp_settings_);
    relaxed_ = std::make_unique<stack_qp::DenseQP>(2 * nv_, 3 * nv_, qp_settings_);
    box_ = std::make_unique<stack_qp::DenseQP>(nv_, nv_, qp_settings_);
  }

 private:
  bp::object qp_computed_torque(double t) {
    const Vec & e = joint_error(q_, ref(RQ));
    const Vec a_star = ref(RA) + kd_ * (ref(RV) - v_) + kp_ * e;
    const Mat & M = mass_matrix(q_);
    const Vec n = pinocchio::nonLinearEffects(model_, data_, CRef(q_), CRef(v_));
    return out(qp_torque(t, Mat::Identity(nv_, nv_), -a_star, M, n, a_star));
  }

  bp::object qp_inverse_dynamics(double t) {
    const TaskState st = evaluate(q_, v_);
    const Mat & J = st.J;
    const Vec a_x =
        ref(RDDX) + kd_ * (ref(RDX) - st.dx) + kp_ * task_error(ref(RX), st.x) - st.dJ_v;
    Mat H = J.transpose() * J;
    Mat JJt = J * J.transpose();
    const double mu = stack_qp::task_damping(JJt, rcond_);
    const Mat & M = mass_matrix(q_);
    const Vec n = pinocchio::nonLinearEffects(model_, data_, CRef(q_), CRef(v_));
    if (m_ >= nv_) {  // not redundant
      H.diagonal().array() += std::max(regularisation_ * H.trace(), mu);
      const Vec g = -(J.transpose() * a_x);
      return out(qp_torque(t, H, g, M, n, H.partialPivLu().solve(-g)));
    }
    Vec e(nv_);
    pinocchio::difference(model_, q_, q_home_, e);
    const Vec a_posture = kp_n_ * e - kd_n_ * v_;
    const double eps = std::max(posture_weight_ * H.trace(), mu);
    H.diagonal().array() += eps;
    const Vec g = -(J.transpose() * a_x) - eps * a_posture;
    JJt.diagonal().array() += eps;
    const Vec a = a_posture + J.transpose() * JJt.partialPivLu().solve(a_x - J * a_posture);
    return out(qp_torque(t, H, g, M, n, a));
  }

  // _AccelerationQP._torque: τ = M a + n for the QP's solution a (``a`` the cost's minimiser)
  Vec qp_torque(double t, const Mat & H, const Vec & g, const Mat & M, const Vec & n,
                const Vec & a) {
    Vec a_lo, a_hi;
    bounds_.acceleration_bounds(q_, v_, dt_, a_lo, a_hi);
    const auto start = std::chrono::steady_clock::now();
    const auto elapsed_us = [&start] {
      return std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start)
          .count();
    };
    Vec tau = M * a + n;
    const Vec l = -tau_max_ - n, u = tau_max_ - n;
    bool feasible = true;
    for (Eigen::Index i = 0; i < nv_; ++i)
      feasible = feasible && a_lo[i] - a[i] <= 0 && a[i] - a_hi[i] <= 0 &&
                 std::abs(tau[i]) - tau_max_[i] <= 0;
    if (feasible) {
      record_.push_back({0.0, 0.0, 0.0, elapsed_us()});
      return tau;
    }
    int code = 1;
    stack_qp::DenseQP * solver = qp_.get();
    if (!qp_->solve(H, g, M, l, u, a_lo, a_hi)) {  // torque and acceleration bounds in conflict
      solve_relaxed(H, g, M, l, u, a_lo, a_hi);
      solver = relaxed_.get();
      code = 2;
    }
    if (!solver->solved()) {  // ProxQP failed on a QP that has a solution: the torque box
      const Vec inf = Vec::Constant(nv_, stack_qp::kInf);
      box_->solve(H, g, M, l, u, -inf, inf);
      solver = box_.get();
      code = 3;
    }
    if (!solver->solved()) {  // and where even that fails, the minimiser's torque clipped
      if (!tau.allFinite())
        raise_control_failed(t, std::string("the QP of ") + spec_.name + " has no solution "
                                "(ProxQP: " + solver->status() + " after " +
                                std::to_string(solver->iterations()) + " iterations)");
      record_.push_back({4.0, static_cast<double>(solver->iterations()), 0.0, elapsed_us()});
      return tau.cwiseMax(-tau_max_).cwiseMin(tau_max_);
    }
    const long active = (solver->z().array().abs() > active_tol_).count();
    record_.push_back({static_cast<double>(code), static_cast<double>(solver->iterations()),
                       static_cast<double>(active), elapsed_us()});
    // feasible to ProxQP's tolerance: the torque within it of its bound, then clipped
    tau = M * solver->x().head(nv_) + n;
    return tau.cwiseMax(-tau_max_).cwiseMin(tau_max_);
  }

  // _AccelerationQP._solve_relaxed: [a, s], a_lo − s ≤ a ≤ a_hi + s, s ≥ 0, cost + w Σ s
  void solve_relaxed(const Mat & H, const Vec & g, const Mat & M, const Vec & l, const Vec & u,
                     const Vec & lb, const Vec & ub) {
    const Eigen::Index n = nv_;
    const Mat I = Mat::Identity(n, n);
    Mat H2 = Mat::Zero(2 * n, 2 * n);
    H2.topLeftCorner(n, n) = H, H2.bottomRightCorner(n, n) = I * w_slack_quadratic_;
    Vec g2(2 * n);
    g2 << g, Vec::Constant(n, w_slack_);
    Mat C2 = Mat::Zero(3 * n, 2 * n);
    C2.block(0, 0, n, n) = M;
    C2.block(n, 0, n, n) = I, C2.block(n, n, n, n) = -I;
    C2.block(2 * n, 0, n, n) = I, C2.block(2 * n, n, n, n) = I;
    const Vec inf = Vec::Constant(n, stack_qp::kInf);
    Vec l2(3 * n), u2(3 * n), lb2(2 * n), ub2(2 * n);
    l2 << l, -inf, lb;
    u2 << u, ub, inf;
    lb2 << -inf, Vec::Zero(n);
    ub2 << inf, inf;
    relaxed_->solve(H2, g2, C2, l2, u2, lb2, ub2);
  }

  using Matrix6x = Eigen::Matrix<double, 6, Eigen::Dynamic>;  // pinocchio::context::Matrix6xs

  bp::object model_obj_;  // keeps the Python model (and so model_) alive
  const Model & model_;
  Data data_;
  Eigen::Index nq_, nv_, m_ = 0, gain_size_ = 0;
  const KernelSpec & spec_;
  Kind kind_;
  double dt_ = 0.0, rcond_ = 1e-3, last_lyapunov_ = std::numeric_limits<double>::quiet_NaN();
  pinocchio::FrameIndex frame_id_ = 0;
  bool pose_ = false, posture_ = false;
  Mat S_, kp_, kd_, ki_, k1_, k2_, lam_, kp_n_, kd_n_, Minv_, M_;
  Matrix6x J6_, dJ6_;
  Vec q_, v_, zero_v_, e_q_, q_home_;
  Vec ref_buf_[6];  // this step's reference fields (q, v, a, x, dx, ddx)
  bp::object ref_;  // this step's Reference
  bool busy_ = false;
  bp::object integral_obj_;  // the ErrorIntegral's array, updated in place
  double * integral_ = nullptr;
  // the QP laws: the limits kept, ProxQP's problems, the per-step record
  stack_qp::JointBounds bounds_;
  stack_qp::QPSettings qp_settings_;
  Vec tau_max_;
  double w_slack_ = 0.0, w_slack_quadratic_ = 0.0, regularisation_ = 0.0, posture_weight_ = 0.0,
         active_tol_ = 0.0;
  std::unique_ptr<stack_qp::DenseQP> qp_, relaxed_, box_;
  std::vector<std::array<double, 4>> record_;  // status, iterations, active, solve_us
  // the adaptive law: θ̂ (the Python controller's array, updated in place), Γ (a scalar, or a
  // matrix when gamma_matrix_ has rows), θ̂ after every step
  bp::object theta_obj_;
  double * theta_ = nullptr;
  Eigen::Index n_theta_ = 0;
  double gamma_scalar_ = 1.0;
  Mat gamma_matrix_;
  std::vector<double> history_;
  std::unique_ptr<stack_consistency::ConsistentProjection> projection_;  // null: none
  // the adaptive law's work vectors, and its first forward pass: each body's velocity and
  // acceleration under w₋
  struct AdaptiveBuffers {
    Vec v_r, a_r, s, w_plus, w_minus, step, tau;
  } adaptive_;
  pinocchio::container::aligned_vector<pinocchio::Motion> v_minus_, a_minus_;
};

bp::object damped_inverse_spd_py(const bp::object & A, double rcond) {
  PyObject * arr = PyArray_FROMANY(A.ptr(), NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY);
  if (arr == nullptr) bp::throw_error_already_set();
  bp::object keep{bp::handle<>(arr)};
  const auto n = PyArray_DIM(reinterpret_cast<PyArrayObject *>(arr), 0);
  const Mat inv = damped_inverse_spd(to_matrix(A, n, n, "A"), rcond);
  npy_intp dims[2] = {static_cast<npy_intp>(n), static_cast<npy_intp>(n)};
  PyObject * res = PyArray_SimpleNew(2, dims, NPY_DOUBLE);
  if (res == nullptr) bp::throw_error_already_set();
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::Map<RowMat>(static_cast<double *>(PyArray_DATA(reinterpret_cast<PyArrayObject *>(res))),
                     n, n) = inv;
  return bp::object(bp::handle<>(res));
}

// stack.controllers.consistency.ConsistentProjection.__call__, as the adaptive kernel computes
// it (for the tests): x's projection and the rounds it took
bp::tuple consistent_projection_py(const bp::object & x, const bp::dict & params) {
  Vec theta(static_cast<Eigen::Index>(bp::len(x)));
  read_vector(x.ptr(), theta, "x");
  stack_consistency::ConsistentProjection proj;
  const auto p = theta.size();
  proj.G = to_matrix(params["G"], p, p, "G");
  const Mat basis = to_matrix(bp::object(params["basis"]).attr("reshape")(40, 4), 40, 4, "basis");
  for (int k = 0; k < 10; ++k) proj.E[k] = basis.middleRows(4 * k, 4);
  proj.stop = bp::extract<double>(params["stop"]);
  proj.rounds = bp::extract<int>(params["rounds"]);
  proj.layer = params.has_key("layer") ? bp::extract<double>(params["layer"])() : 0.0;
  proj(theta);
  npy_intp dims[1] = {static_cast<npy_intp>(p)};
  PyObject * res = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
  if (res == nullptr) bp::throw_error_already_set();
  std::copy(theta.data(), theta.data() + p,
            static_cast<double *>(PyArray_DATA(reinterpret_cast<PyArrayObject *>(res))));
  return bp::make_tuple(bp::object(bp::handle<>(res)), proj.rounds_max);
}

void * init_numpy() {
  import_array();
  return nullptr;
}

}  // namespace

BOOST_PYTHON_MODULE(_laws) {
  init_numpy();
  bp::object errors = bp::import("stack.errors");
  g_invalid_argument = bp::object(errors.attr("InvalidArgument")).ptr();
  Py_INCREF(g_invalid_argument);  // held for the life of the process
  g_control_failed = bp::object(errors.attr("ControlFailed")).ptr();
  Py_INCREF(g_control_failed);
  bp::scope().attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  // the ProxQP the QP laws' kernels were compiled with (header-only: its solver is in here)
  bp::scope().attr("PROXSUITE_VERSION") = PROXSUITE_VERSION;
  bp::list names;
  bp::dict gains;
  for (const auto & k : kLaws) {
    names.append(k.name);
    bp::list g;
    for (const auto & w : split_words(k.gains)) g.append(w);
    gains[k.name] = bp::tuple(g);
  }
  bp::scope().attr("NAMES") = bp::tuple(names);
  bp::scope().attr("GAINS") = gains;
  bp::def("damped_inverse_spd", &damped_inverse_spd_py, bp::args("A", "rcond"),
          "stack.task_space.damped_inverse_spd, as the kernels compute it (for the tests).");
  bp::def("consistent_projection", &consistent_projection_py, bp::args("x", "params"),
          "ConsistentProjection's step as the adaptive kernel computes it (for the tests): "
          "(the projection of x, rounds).");
  bp::class_<Law, boost::noncopyable>(
      "Law", "The compiled kernel of one control law (stack/controllers/kernels/laws.cpp).",
      bp::init<bp::object, std::string, bp::dict>(bp::args("self", "model", "name", "params")))
      .def("compute", &Law::compute, bp::args("self", "t", "q", "v", "ref"))
      .def("set_gain", &Law::set_gain, bp::args("self", "name", "value"))
      .def("set_dt", &Law::set_dt, bp::args("self", "dt"))
      .def("record", &Law::record, bp::args("self"),
           "The QP laws' per-step record, (N, 4): status, iterations, active, solve_us.")
      .def("reset_qp", &Law::reset_qp, bp::args("self"),
           "A new run of a QP law: its record cleared, its ProxQP problems new.")
      .def("set_gamma", &Law::set_gamma, bp::args("self", "value"))
      .def("history", &Law::history, bp::args("self"),
           "The adaptive law's θ̂ after every step, (N, p).")
      .def("clear_history", &Law::clear_history, bp::args("self"))
      .def("set_projection", &Law::set_projection, bp::args("self", "value"))
      .def("projection_record", &Law::projection_record, bp::args("self"),
           "The adaptive law's projection since the last clear: (steps projected, most "
           "rounds, capped steps).")
      .add_property("last_lyapunov", &Law::last_lyapunov, &Law::set_last_lyapunov);
}
