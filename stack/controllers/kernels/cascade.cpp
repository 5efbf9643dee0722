// The cascade law's kernel: stack.controllers.cascade.Backstepping.compute (derivation there).

#include "law.hpp"

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/rnea.hpp>

namespace stack_laws {

bp::object Law::backstepping() {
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

}  // namespace stack_laws
