// The joint-space laws' kernels: stack.controllers.kinematic (kinematic-p, kinematic-pi) and
// stack.controllers.joint (computed-torque, pd-gravity, pid-gravity).

#include "law.hpp"

#include <pinocchio/algorithm/rnea.hpp>

namespace stack_laws {

bp::object Law::kinematic(bool with_integral) {
  const Vec & e = joint_error(q_, ref(RQ));
  Vec qdot = ref(RV) + kp_ * e;
  if (with_integral) qdot += ki_ * integrate(e);
  return out(qdot);
}

bp::object Law::computed_torque() {
  const Vec & e = joint_error(q_, ref(RQ));
  const Vec a = ref(RA) + kd_ * (ref(RV) - v_) + kp_ * e;
  return out(pinocchio::rnea(model_, data_, CRef(q_), CRef(v_), CRef(a)));
}

bp::object Law::joint_pd_gravity(bool with_integral) {
  const Vec & e = joint_error(q_, ref(RQ));
  Vec tau = kp_ * e + kd_ * (ref(RV) - v_);
  if (with_integral) tau += ki_ * integrate(e);
  return out(tau + pinocchio::computeGeneralizedGravity(model_, data_, CRef(q_)));
}

}  // namespace stack_laws
