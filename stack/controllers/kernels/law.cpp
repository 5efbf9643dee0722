// The Law's set-up (parameters, gains, the step's dispatch and reference) and the helpers
// every law family shares; the only file that uses NumPy's C API (law.hpp says what is where).

#include "law.hpp"

#include <pinocchio/algorithm/cholesky.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>

#include <boost/python/extract.hpp>
#include <boost/python/list.hpp>

#include <Eigen/Eigenvalues>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <algorithm>
#include <sstream>

namespace stack_laws {

const KernelSpec kLaws[15] = {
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
    {"adaptive-computed-torque", Kind::AdaptiveComputedTorque, "lam kd", false, false, true},
    {"mpc-filter", Kind::MPCFilter, "", false, false, true}};

namespace {
bool is_qp(Kind kind) {
  return kind == Kind::QPComputedTorque || kind == Kind::QPInverseDynamics ||
         kind == Kind::MPCFilter;
}
const char * const kRefNames[] = {"ref.q", "ref.v", "ref.a", "ref.x", "ref.dx", "ref.ddx"};
}  // namespace

std::vector<std::string> split_words(const char * text) {
  std::vector<std::string> words;
  std::istringstream in(text);
  for (std::string w; in >> w;) words.push_back(w);
  return words;
}

PyObject * g_invalid_argument = PyExc_ValueError;
PyObject * g_control_failed = PyExc_RuntimeError;

// stack.errors.ControlFailed(time, cause)
void raise_control_failed(double t, const std::string & cause) {
  PyObject * exc = PyObject_CallFunction(g_control_failed, "ds", t, cause.c_str());
  if (exc != nullptr) {
    PyErr_SetObject(g_control_failed, exc);
    Py_DECREF(exc);
  }
  bp::throw_error_already_set();
  throw std::logic_error("unreachable");
}

void raise(PyObject * type, const std::string & message) {
  PyErr_SetString(type, message.c_str());
  bp::throw_error_already_set();
  throw std::logic_error("unreachable");
}

namespace {
void * import_numpy() {
  import_array();
  return nullptr;
}
}  // namespace

void init_numpy() {
  import_numpy();
  if (PyErr_Occurred()) bp::throw_error_already_set();
}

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

bp::object new_matrix(Eigen::Index rows, Eigen::Index cols, double ** data) {
  npy_intp dims[2] = {static_cast<npy_intp>(rows), static_cast<npy_intp>(cols)};
  PyObject * arr = PyArray_SimpleNew(2, dims, NPY_DOUBLE);
  if (arr == nullptr) bp::throw_error_already_set();
  *data = static_cast<double *>(PyArray_DATA(reinterpret_cast<PyArrayObject *>(arr)));
  return bp::object(bp::handle<>(arr));
}

double * shared_vector(const bp::object & obj, Eigen::Index size, const char * name) {
  auto * a = reinterpret_cast<PyArrayObject *>(obj.ptr());
  if (!PyArray_Check(obj.ptr()) || PyArray_TYPE(a) != NPY_DOUBLE || PyArray_NDIM(a) != 1 ||
      PyArray_DIM(a, 0) != size || !PyArray_ISCARRAY(a))
    raise(g_invalid_argument, std::string(name) + " must be a writable contiguous float64 " +
                                "array of " + std::to_string(size) + " entries");
  return static_cast<double *>(PyArray_DATA(a));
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

bp::object damped_inverse_spd_py(const bp::object & A, double rcond) {
  PyObject * arr = PyArray_FROMANY(A.ptr(), NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY);
  if (arr == nullptr) bp::throw_error_already_set();
  bp::object keep{bp::handle<>(arr)};
  const auto n = PyArray_DIM(reinterpret_cast<PyArrayObject *>(arr), 0);
  const Mat inv = damped_inverse_spd(to_matrix(A, n, n, "A"), rcond);
  double * data;
  bp::object res = new_matrix(n, n, &data);
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::Map<RowMat>(data, n, n) = inv;
  return res;
}

// stack.controllers.consistency.ConsistentProjection.__call__, as the adaptive kernel computes
// it (for the tests): x's projection and the rounds it took
bp::tuple consistent_projection_py(const bp::object & x, const bp::dict & params) {
  Vec theta(static_cast<Eigen::Index>(bp::len(x)));
  read_vector(x.ptr(), theta, "x");
  const auto p = theta.size();
  const Mat G = to_matrix(params["G"], p, p, "G");
  const Mat basis = to_matrix(bp::object(params["basis"]).attr("reshape")(40, 4), 40, 4, "basis");
  const double stop = bp::extract<double>(params["stop"]);
  const int max_rounds = bp::extract<int>(params["rounds"]);
  const double layer = params.has_key("layer") ? bp::extract<double>(params["layer"])() : 0.0;
  const int rounds = project_once(G, basis, stop, max_rounds, layer, theta);
  double * data;
  bp::object res = new_vector(p, &data);
  VecMap(data, p) = theta;
  return bp::make_tuple(res, rounds);
}

// ----------------------------------------------------------------- the Law's set-up
Law::Law(bp::object model_obj, const std::string & name, bp::dict params)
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
  q_.resize(nq_), v_.resize(nv_), u_.resize(nv_), zero_v_ = Vec::Zero(nv_), e_q_.resize(nv_);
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
    integral_ = shared_vector(integral_obj_, gain_size_, "integral");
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
    // NullSpacePosture.target: "home" (the QP laws send none) or "reference"
    const std::string target =
        bp::extract<std::string>(bp::dict(p).get("target", "home"))();
    if (target != "home" && target != "reference")
      raise(g_invalid_argument, "unknown posture target " + target +
                                    "; valid targets: home, reference");
    posture_ref_ = target == "reference";
  }
  if (is_qp(kind_)) read_qp(params);
  if (kind_ == Kind::AdaptiveComputedTorque) read_adaptive(params);
}

void Law::set_gain(const std::string & name, const bp::object & value) {
  // backstepping's k2 acts on the joint-velocity error (Backstepping.gain_size)
  const Eigen::Index n = name == "k2" ? nv_ : gain_size_;
  gain(name) = to_matrix(value, n, n, name.c_str());
}

bp::object Law::compute(double t, bp::object q, bp::object v, bp::object ref) {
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
    case Kind::MPCFilter:
      raise(g_invalid_argument, "mpc-filter filters the mpc law's command: call filter()");
  }
  raise(PyExc_RuntimeError, "unknown law");
}

Mat & Law::gain(const std::string & name) {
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
                                " has no member here (law.cpp)");
}

const KernelSpec & Law::spec_of(const std::string & name) {
  std::string valid;
  for (const auto & k : kLaws) {
    if (name == k.name) return k;
    valid += (valid.empty() ? "" : ", ") + std::string(k.name);
  }
  raise(g_invalid_argument, "no compiled law " + name + "; compiled laws: " + valid);
}

// a Reference (a tuple) by index, any other object by attribute, as the Python bodies read it
const Vec & Law::ref(RefField f) {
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

const Vec & Law::joint_error(const Vec & q, const Vec & q_ref) {
  pinocchio::difference(model_, q, q_ref, e_q_);
  return e_q_;
}

VecMap Law::integrate(const Vec & e) {
  VecMap I(integral_, e.size());
  I += e * dt_;
  return I;
}

void interpolate_configuration(const Model & model, const Vec & q0, const Vec & q1, double u,
                               Vec & out) {
  pinocchio::interpolate(model, CRef(q0), CRef(q1), u, out);
}

void normalize_configuration(const Model & model, Vec & q) { pinocchio::normalize(model, q); }

bp::object Law::out(const Vec & value) {
  double * data;
  bp::object arr = new_vector(value.size(), &data);
  VecMap(data, value.size()) = value;
  return arr;
}

// M⁻¹ by Pinocchio's sparse Cholesky of M (the Python laws use the ABA-based
// computeMinverse, which the library does not instantiate for a q argument: same M⁻¹ to
// rounding, and this one costs no extra compile time)
const Mat & Law::minverse(const Vec & q) {
  mass_matrix(q);
  pinocchio::cholesky::decompose(model_, data_);
  Minv_.resize(nv_, nv_);
  pinocchio::cholesky::computeMinv(model_, data_, Minv_);
  return Minv_;
}

const Mat & Law::mass_matrix(const Vec & q) {
  M_ = pinocchio::crba(model_, data_, CRef(q));
  symmetrize_from_upper(M_);
  return M_;
}

}  // namespace stack_laws
