// Compiled kernels of the control laws: the same arithmetic as the Python bodies in
// stack/controllers/{kinematic,joint,task,cascade,adaptive,qp}.py, which stay the reference
// (the tests compare the two to 1e-10), done in one call so a control step costs about as much
// as the Pinocchio calls it needs. Optional: without a C++ compiler the package installs
// without this extension and every law runs its Python body (kernels/__init__.py).
//
// A `Law` is built from the controller's own pinocchio.Model (taken by reference through
// boost.python, as Pinocchio's bindings share their registry) and a dict of parameters
// (gains as matrices by their Python names, the task rows, the posture, the integral's numpy
// array). A controller holds it as its `kernel`; `kernel.compute(t, q, v, ref)` is its step
// on the compiled backend, `ref` the Reference NamedTuple (q, v, a, x, dx, ddx). The integral
// lives in the Python ErrorIntegral's array and is updated in place, so `state["integral"]`
// and the Python law see the same value.
//
// One translation unit per law family, compiled in parallel (CMakeLists.txt): law.cpp (the
// class's set-up, the reference and the NumPy conversions: the only file that sees NumPy's C
// API), joint.cpp, task.cpp, cascade.cpp, adaptive.cpp, qp_laws.cpp (the only one that sees
// ProxQP's headers: its state is the incomplete QPState here), consistency.cpp (the adaptive
// law's projection, the incomplete Projection here) and module.cpp (the Python binding);
// qp_laws.cpp holds the mpc law's limit filter too (Law::filter, a part of a law: kLaws' last
// row), and mpc.cpp the mpc law's solve (MPCStep, mpc.hpp: the only file that sees crocoddyl's
// headers, built only where CMake finds them).
//
// Helpers that exist in both languages carry the Python name: damped_inverse_spd
// (stack.task_space), evaluate and task_error (TaskSpace.evaluate, TaskSpace.error),
// posture_torque (NullSpacePosture.torque); damped_inverse_spd is exported for the tests.
#pragma once

#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

#include <boost/python/dict.hpp>
#include <boost/python/object.hpp>
#include <boost/python/tuple.hpp>

#include <Eigen/Core>

#include "projection.hpp"

#include <array>
#include <limits>
#include <memory>
#include <string>
#include <vector>

namespace stack_laws {

namespace bp = boost::python;
using pinocchio::Data;
using pinocchio::Model;
using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;
using CVecMap = Eigen::Map<const Vec>;
using VecMap = Eigen::Map<Vec>;
using CRef = Eigen::Ref<const Vec>;  // the argument type Pinocchio's library is instantiated for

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
  AdaptiveComputedTorque,
  MPCFilter  // the mpc law's limit filter (a part, not a law: filter(), not compute())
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
extern const KernelSpec kLaws[15];
// kLaws' last row is a part of a law (the mpc law's LimitFilter), not a registry law
constexpr int kLawCount = 14;

std::vector<std::string> split_words(const char * text);

enum RefField { RQ = 0, RV, RA, RX, RDX, RDDX };

// ------------------------------------------------------------- shared helpers (law.cpp)
// stack.errors.InvalidArgument (a ValueError) and ControlFailed, set when the module is imported
extern PyObject * g_invalid_argument;
extern PyObject * g_control_failed;
[[noreturn]] void raise_control_failed(double t, const std::string & cause);  // ControlFailed
[[noreturn]] void raise(PyObject * type, const std::string & message);
void init_numpy();  // NumPy's C API, for law.cpp (the one file that uses it)
// Copies a vector of dst.size() floats into `dst` (a preallocated VectorXd: the argument type
// Pinocchio's library is instantiated for, so no algorithm is compiled again here)
void read_vector(PyObject * obj, Vec & dst, const char * name);
Mat to_matrix(const bp::object & obj, Eigen::Index rows, Eigen::Index cols, const char * name);
// a new float64 array of (rows,) or (rows, cols), C order, and its data
bp::object new_vector(Eigen::Index size, double ** data);
bp::object new_matrix(Eigen::Index rows, Eigen::Index cols, double ** data);
// the data of `obj`, a writable contiguous float64 vector of `size` entries (shared in place)
double * shared_vector(const bp::object & obj, Eigen::Index size, const char * name);
void symmetrize_from_upper(Mat & M);
// q on the configuration space (pinocchio::interpolate, normalize), compiled in law.cpp only:
// the mpc solve's (mpc.cpp) shift and preview use them without Pinocchio's inline visitors
void interpolate_configuration(const Model & model, const Vec & q0, const Vec & q1, double u,
                               Vec & out);
void normalize_configuration(const Model & model, Vec & q);
// stack.task_space.damped_inverse_spd: the inverse in the eigenbasis, damped along
// eigen-directions below rcond·w_max
Mat damped_inverse_spd(const Mat & A, double rcond);
bp::object damped_inverse_spd_py(const bp::object & A, double rcond);
// ConsistentProjection's step as the adaptive kernel computes it (the tests)
bp::tuple consistent_projection_py(const bp::object & x, const bp::dict & params);

// the QP laws' state (qp_laws.cpp: ProxQP's problems, the limits, the settings, the record),
// complete only there; the adaptive law's projection is projection.hpp's
struct QPState;
struct QPStateDeleter {
  void operator()(QPState * p) const;
};
class Law {
 public:
  Law(bp::object model_obj, const std::string & name, bp::dict params);

  // gain `name` of this law (its Python name), as an n × n matrix
  void set_gain(const std::string & name, const bp::object & value);
  void set_dt(double dt) { dt_ = dt; }
  double last_lyapunov() const { return last_lyapunov_; }
  void set_last_lyapunov(double value) { last_lyapunov_ = value; }
  bp::object compute(double t, bp::object q, bp::object v, bp::object ref);

  // the adaptive law (adaptive.cpp, consistency.cpp)
  void set_gamma(const bp::object & value);  // Γ: a number (× the identity) or a matrix
  void set_projection(const bp::object & value);
  bp::tuple projection_record() const;
  bp::object history() const;  // θ̂ after every step since the last clear, (N, p)
  void clear_history();
  // the QP laws (qp_laws.cpp)
  bp::object record() const;  // the per-step record, (N, 4): status, iterations, active, solve_us
  void reset_qp();            // a new run: the record cleared and ProxQP's problems new
  bp::object row_counts() const;  // the torque laws' collision rows of each step, (N,)
  // the mpc law's limit filter (LimitFilter.filter): the torque nearest the command u in the
  // inertia metric under the one-step limits
  bp::object filter(double t, bp::object q, bp::object v, bp::object u);

 private:
  Mat & gain(const std::string & name);
  static const KernelSpec & spec_of(const std::string & name);
  // the reference field f of this step, read into its buffer
  const Vec & ref(RefField f);
  // e = q_d ⊖ q [rad] (in e_q_)
  const Vec & joint_error(const Vec & q, const Vec & q_ref);
  // ∫e dt, updated before use as in the report (ErrorIntegral.add)
  VecMap integrate(const Vec & e);
  static bp::object out(const Vec & value);
  const Mat & minverse(const Vec & q);
  const Mat & mass_matrix(const Vec & q);

  // joint.cpp
  bp::object kinematic(bool with_integral);
  bp::object computed_torque();
  bp::object joint_pd_gravity(bool with_integral);

  // task.cpp
  struct TaskState {
    Vec x, dx, dJ_v;
    Mat J;
  };
  TaskState evaluate(const Vec & q, const Vec & v);
  Vec task_error(const Vec & x_ref, const Vec & x) const;
  Vec posture_torque(const Mat & J, const Mat & Lambda, const Mat & Minv_Jt);
  Vec posture_torque(const Mat & J);
  bp::object resolved_rate();
  bp::object task_feed_forward();
  bp::object operational_space();
  bp::object task_pd_gravity(bool with_integral);

  // cascade.cpp
  bp::object backstepping();

  // adaptive.cpp
  void read_adaptive(const bp::dict & params);
  bp::object adaptive_computed_torque();
  const Vec & regressor_products(const Vec & w_plus, const Vec & w_minus, const Vec & a_r,
                                 const VecMap & theta, Vec & step);

  // qp_laws.cpp
  void read_qp(const bp::dict & params);
  bp::object qp_computed_torque(double t);
  bp::object qp_inverse_dynamics(double t);
  Vec qp_torque(double t, const Mat & H, const Vec & g, const Mat & M, const Vec & n,
                const Vec & a);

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
  bool posture_ref_ = false;  // the posture follows the reference's joints, not q_home
  Mat S_, kp_, kd_, ki_, k1_, k2_, lam_, kp_n_, kd_n_, Minv_, M_;
  Matrix6x J6_, dJ6_;
  Vec q_, v_, zero_v_, e_q_, q_home_, u_;
  Vec ref_buf_[6];  // this step's reference fields (q, v, a, x, dx, ddx)
  bp::object ref_;  // this step's Reference
  bool busy_ = false;
  bp::object integral_obj_;  // the ErrorIntegral's array, updated in place
  double * integral_ = nullptr;
  std::unique_ptr<QPState, QPStateDeleter> qp_;  // the QP laws: null for the others
  // the adaptive law: θ̂ (the Python controller's array, updated in place), Γ (a scalar, or a
  // matrix when gamma_matrix_ has rows), θ̂ after every step
  bp::object theta_obj_;
  double * theta_ = nullptr;
  Eigen::Index n_theta_ = 0;
  double gamma_scalar_ = 1.0;
  Mat gamma_matrix_;
  std::vector<double> history_;
  std::unique_ptr<Projection, ProjectionDeleter> projection_;  // null: none
  // the adaptive law's work vectors, and its first forward pass: each body's velocity and
  // acceleration under w₋
  struct AdaptiveBuffers {
    Vec v_r, a_r, s, w_plus, w_minus, step, tau;
  } adaptive_;
  std::vector<pinocchio::Motion> v_minus_, a_minus_;
};

}  // namespace stack_laws
