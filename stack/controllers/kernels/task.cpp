// The task-space laws' kernels (stack.controllers.task, stack.controllers.kinematic's
// resolved-rate) and what they share with the cascade and QP laws: the task's evaluation and
// error (stack.task_space.TaskSpace) and the null-space posture (NullSpacePosture.torque).

#include "law.hpp"

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/spatial/explog.hpp>

namespace stack_laws {

// stack.task_space.TaskSpace.evaluate. The frame Jacobian from the joints' (computeJointJacobians
// and getFrameJacobian: the same J as computeFrameJacobian, to rounding): both are compiled in
// Pinocchio's library, where computeFrameJacobian, an inline template, would compile its joint
// visitors here again (36 s and 0.8 GB of this file's build, measured)
Law::TaskState Law::evaluate(const Vec & q, const Vec & v) {
  pinocchio::forwardKinematics(model_, data_, CRef(q), CRef(v), CRef(zero_v_));
  pinocchio::computeJointJacobians(model_, data_, CRef(q));
  J6_.setZero();
  pinocchio::getFrameJacobian(model_, data_, frame_id_, pinocchio::LOCAL_WORLD_ALIGNED, J6_);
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
Vec Law::task_error(const Vec & x_ref, const Vec & x) const {
  if (!pose_) return x_ref - x;
  Vec e(6);
  const Eigen::Matrix3d R_err = pinocchio::exp3(Eigen::Vector3d(x_ref.tail<3>())) *
                                pinocchio::exp3(Eigen::Vector3d(x.tail<3>())).transpose();
  e << x_ref.head<3>() - x.head<3>(), pinocchio::log3(R_err);
  return e;
}

// NullSpacePosture.torque with J̄ᵀ = (M⁻¹Jᵀ Λ)ᵀ; after minverse(q_) this step, so M_ is M(q).
// Its target: (q_home, 0), or the reference's joints (q_ref, v_ref) (posture_ref_)
Vec Law::posture_torque(const Mat & J, const Mat & Lambda, const Mat & Minv_Jt) {
  const Mat Jbar_T = (Minv_Jt * Lambda).transpose();
  const Mat & M = M_;
  Vec e(nv_);
  Vec a0;
  if (posture_ref_) {
    pinocchio::difference(model_, q_, ref(RQ), e);
    a0 = kp_n_ * e + kd_n_ * (ref(RV) - v_);
  } else {
    pinocchio::difference(model_, q_, q_home_, e);
    a0 = kp_n_ * e - kd_n_ * v_;
  }
  const Vec tau0 = M * a0;
  return tau0 - J.transpose() * (Jbar_T * tau0);
}

Vec Law::posture_torque(const Mat & J) {
  const Mat Minv_Jt = minverse(q_) * J.transpose();
  const Mat Lambda = damped_inverse_spd(J * Minv_Jt, rcond_);
  return posture_torque(J, Lambda, Minv_Jt);
}

bp::object Law::resolved_rate() {
  const TaskState st = evaluate(q_, zero_v_);
  const Mat J_pinv = st.J.transpose() * damped_inverse_spd(st.J * st.J.transpose(), rcond_);
  return out(J_pinv * (ref(RDX) + kp_ * task_error(ref(RX), st.x)));
}

bp::object Law::task_feed_forward() {
  const Vec & q_d = ref(RQ);
  const Vec & v_d = ref(RV);
  const TaskState st = evaluate(q_d, v_d);
  const Mat Minv_Jt = minverse(q_d) * st.J.transpose();
  const Mat Lambda = damped_inverse_spd(st.J * Minv_Jt, rcond_);
  const Vec & n = pinocchio::nonLinearEffects(model_, data_, CRef(q_d), CRef(v_d));
  return out(st.J.transpose() * (Lambda * (ref(RDDX) - st.dJ_v)) + n);
}

bp::object Law::operational_space() {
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

bp::object Law::task_pd_gravity(bool with_integral) {
  const TaskState st = evaluate(q_, v_);
  const Vec e = task_error(ref(RX), st.x);
  Vec F = kp_ * e + kd_ * (ref(RDX) - st.dx);
  if (with_integral) F += ki_ * integrate(e);
  const Vec & g = pinocchio::computeGeneralizedGravity(model_, data_, CRef(q_));
  Vec tau = st.J.transpose() * F + g;
  if (posture_) tau += posture_torque(st.J);
  return out(tau);
}

}  // namespace stack_laws
