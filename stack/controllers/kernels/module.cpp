// The extension module stack.controllers.kernels._laws: the Law class and the helpers the
// tests call, bound with Boost.Python (what is where: law.hpp).

#include "collision.hpp"
#include "law.hpp"

#include <pinocchio/config.hpp>
#include <proxsuite/config.hpp>  // the version only: ProxQP's solver is in qp_laws.cpp

#include <boost/python.hpp>

#ifdef STACK_WITH_CROCODDYL
#include <crocoddyl/config.hpp>  // the version only: the mpc law's solve is in mpc.cpp

#include "mpc.hpp"
#endif

using stack_laws::Law;
namespace bp = boost::python;

BOOST_PYTHON_MODULE(_laws) {
  stack_laws::init_numpy();
  bp::object errors = bp::import("stack.errors");
  stack_laws::g_invalid_argument = bp::object(errors.attr("InvalidArgument")).ptr();
  Py_INCREF(stack_laws::g_invalid_argument);  // held for the life of the process
  stack_laws::g_control_failed = bp::object(errors.attr("ControlFailed")).ptr();
  Py_INCREF(stack_laws::g_control_failed);
  bp::scope().attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  // the ProxQP the QP laws' kernels were compiled with (header-only: its solver is in here)
  bp::scope().attr("PROXSUITE_VERSION") = PROXSUITE_VERSION;
  // what a task law's null-space posture can follow (NullSpacePosture.target)
  bp::scope().attr("POSTURE_TARGETS") = bp::make_tuple("home", "reference");
  bp::list names;
  bp::dict gains;
  for (int i = 0; i < stack_laws::kLawCount; ++i) {
    const auto & k = stack_laws::kLaws[i];
    names.append(k.name);
    bp::list g;
    for (const auto & w : stack_laws::split_words(k.gains)) g.append(w);
    gains[k.name] = bp::tuple(g);
  }
  bp::scope().attr("NAMES") = bp::tuple(names);
  bp::scope().attr("GAINS") = gains;
  // the kernels of parts of a law, not in the registry: the mpc law's limit filter
  bp::scope().attr("PARTS") = bp::make_tuple(stack_laws::kLaws[stack_laws::kLawCount].name);
  bp::def("damped_inverse_spd", &stack_laws::damped_inverse_spd_py, bp::args("A", "rcond"),
          "stack.task_space.damped_inverse_spd, as the kernels compute it (for the tests).");
  bp::def("consistent_projection", &stack_laws::consistent_projection_py,
          bp::args("x", "params"),
          "ConsistentProjection's step as the adaptive kernel computes it (for the tests): "
          "(the projection of x, rounds).");
  bp::class_<Law, boost::noncopyable>(
      "Law", "The compiled kernel of one control law (stack/controllers/kernels/law.hpp).",
      bp::init<bp::object, std::string, bp::dict>(bp::args("self", "model", "name", "params")))
      .def("compute", &Law::compute, bp::args("self", "t", "q", "v", "ref"))
      .def("set_gain", &Law::set_gain, bp::args("self", "name", "value"))
      .def("set_dt", &Law::set_dt, bp::args("self", "dt"))
      .def("record", &Law::record, bp::args("self"),
           "The QP laws' per-step record, (N, 4): status, iterations, active, solve_us.")
      .def("row_counts", &Law::row_counts, bp::args("self"),
           "The collision rows of each step of a torque QP law with them, (N,).")
      .def("filter", &Law::filter, bp::args("self", "t", "q", "v", "u"),
           "The mpc law's limit filter (LimitFilter.filter): the torque [N·m] nearest u.")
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
  using stack_laws::CollisionRows;
  bp::class_<CollisionRows, boost::noncopyable>(
      "CollisionRows",
      "Collision.rows in one call (stack/controllers/kernels/collision.hpp).",
      bp::init<bp::object, bp::dict>(bp::args("self", "model", "params")))
      .def("rows", &CollisionRows::rows,
           bp::args("self", "data", "geom", "gdata", "q", "v", "influence"),
           "(index, d, n, J) of the pairs within influence [m], with v also d_dot, drift.");
#ifdef STACK_WITH_CROCODDYL
  // the crocoddyl the mpc law's solve was compiled against (it runs only with that one)
  bp::scope().attr("CROCODDYL_VERSION") = CROCODDYL_VERSION;
  using stack_laws::MPCStep;
  bp::class_<MPCStep, boost::noncopyable>(
      "MPCStep", "The mpc law's solve in one call (stack/controllers/kernels/mpc.hpp).",
      bp::init<bp::object, bp::object, bp::dict>(
          bp::args("self", "solver", "model", "params")))
      .def("solve", &MPCStep::solve_py,
           bp::args("self", "shift", "x0", "x_refs", "targets", "iters"),
           "(u0, solve_us, iterations, cost, stop, excess, step_length, finite, speed).")
      .def("set_preview", &MPCStep::set_preview,
           bp::args("self", "t0", "dt", "q", "v", "x", "S"),
           "The reference's sampled rows (MPC.set_preview).")
      .def("solve_ahead", &MPCStep::solve_ahead_py,
           bp::args("self", "t", "shift", "x0", "iters", "offset"),
           "solve() with the knots' references read from the preview at t (MPC._ahead).")
      .def("forget_plan", &MPCStep::forget_plan, bp::args("self"),
           "A new run: the next solve starts cold.")
      .def("plan", &MPCStep::plan, bp::args("self"), "The kept plan: (xs, us) arrays.")
      .def("guess", &MPCStep::guess, bp::args("self"),
           "The last solve's initial guess: (xs, us) as lists of arrays.");
#endif
}
