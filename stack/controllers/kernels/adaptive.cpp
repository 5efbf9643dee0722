// The adaptive law's kernel: stack.controllers.adaptive.AdaptiveComputedTorque.compute
// (derivation there); its projection onto consistent parameters is in consistency.cpp.

#include "law.hpp"

#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/regressor.hpp>

#include <boost/python/extract.hpp>

#include <algorithm>
#include <cmath>

namespace stack_laws {

void Law::read_adaptive(const bp::dict & params) {
  if (!params.has_key("theta") || !params.has_key("gamma"))
    raise(g_invalid_argument, "law adaptive-computed-torque needs params['theta'] and "
                              "params['gamma']");
  theta_obj_ = params["theta"];
  n_theta_ = 10 * (model_.njoints - 1);
  theta_ = shared_vector(theta_obj_, n_theta_, "theta");
  set_gamma(params["gamma"]);
  set_projection(params.has_key("projection") ? bp::object(params["projection"]) : bp::object());
}

void Law::set_gamma(const bp::object & value) {
  bp::extract<double> scalar(value);
  if (scalar.check()) {
    gamma_scalar_ = scalar(), gamma_matrix_.resize(0, 0);
    return;
  }
  gamma_matrix_ = to_matrix(value, n_theta_, n_theta_, "gamma");
}

// the projection onto consistent parameters: None (none), or a dict of Γ' (its metric's
// inverse, G), the pseudo-inertia basis (10, 4, 4), stop, rounds and the layer δ
void Law::set_projection(const bp::object & value) {
  projection_.reset();
  if (value.is_none()) return;
  const Mat G = to_matrix(value["G"], n_theta_, n_theta_, "projection G");
  const Mat basis = to_matrix(bp::object(value["basis"]).attr("reshape")(40, 4), 40, 4,
                              "projection basis");
  const double stop = bp::extract<double>(value["stop"]);
  const int rounds = bp::extract<int>(value["rounds"]);
  const double layer = bp::extract<double>(value["layer"]);
  projection_.reset(new_projection(G, basis, stop, rounds, layer));
}

// the projection's counts since the last clear: steps projected, most rounds, capped steps
bp::tuple Law::projection_record() const {
  if (!projection_) return bp::make_tuple(0, 0, 0);
  const std::array<long, 3> c = counts(*projection_);
  return bp::make_tuple(c[0], static_cast<int>(c[1]), c[2]);
}

bp::object Law::history() const {
  const auto rows = n_theta_ ? history_.size() / n_theta_ : 0;
  double * data;
  bp::object arr = new_matrix(static_cast<Eigen::Index>(rows), n_theta_, &data);
  std::copy(history_.begin(), history_.end(), data);
  return arr;
}

void Law::clear_history() {
  history_.clear();
  if (projection_) reset(*projection_);
}

bp::object Law::adaptive_computed_torque() {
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
  if (projection_) project(*projection_, theta);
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
// −2 V_i(w₋), as w₋ = −s/2. The kinematics are Pinocchio's forwardKinematics (v_i, a_i; the
// gravity term a_i −= ⁱX_0 g, as rnea's a_gf), the backward pass sums the wrenches in the world
// frame and projects them on the joints' world motion subspaces (computeJointJacobians): the
// library's compiled algorithms, no joint visitor compiled here (52 s of this file's build,
// measured). Tests compare the result with the Python body's explicit Y.
const Vec & Law::regressor_products(const Vec & w_plus, const Vec & w_minus, const Vec & a_r,
                                    const VecMap & theta, Vec & step) {
  const auto n = static_cast<pinocchio::JointIndex>(model_.njoints);
  const auto with_gravity = [this, n] {
    for (pinocchio::JointIndex i = 1; i < n; ++i)
      data_.a[i] -= data_.oMi[i].actInv(model_.gravity);
  };
  pinocchio::forwardKinematics(model_, data_, CRef(q_), CRef(w_minus), CRef(a_r));
  with_gravity();
  v_minus_.assign(data_.v.begin(), data_.v.end());
  a_minus_.assign(data_.a.begin(), data_.a.end());
  pinocchio::forwardKinematics(model_, data_, CRef(q_), CRef(w_plus), CRef(a_r));
  with_gravity();
  pinocchio::computeJointJacobians(model_, data_, CRef(q_));  // data_.J: the world S_j
  Eigen::Matrix<double, 6, 10> B;
  for (pinocchio::JointIndex i = 1; i < n; ++i) {
    B = 2.0 * pinocchio::bodyRegressor(data_.v[i], data_.a[i]) -
        pinocchio::bodyRegressor(v_minus_[i], a_minus_[i]);
    const auto col = 10 * static_cast<Eigen::Index>(i - 1);
    const pinocchio::Force f(B * theta.segment<10>(col));
    data_.f[i] = data_.oMi[i].act(f);  // in the world frame
    step.segment<10>(col).noalias() = -2.0 * (B.transpose() * v_minus_[i].toVector());
  }
  data_.tau.setZero();
  for (pinocchio::JointIndex i = n - 1; i > 0; --i) {
    data_.tau.segment(model_.idx_vs[i], model_.nvs[i]).noalias() =
        data_.J.middleCols(model_.idx_vs[i], model_.nvs[i]).transpose() * data_.f[i].toVector();
    const pinocchio::JointIndex parent = model_.parents[i];
    if (parent > 0) data_.f[parent] += data_.f[i];
  }
  return data_.tau;
}

}  // namespace stack_laws
