"""Is crocoddyl usable with this Pinocchio? A tiny solve in a child process, once per process.

The optimal-control libraries' install check, for the ``mpc`` law and ``--trajectory optimal``
alike (:func:`solvers` imports both libraries once it has passed).

crocoddyl's and mim-solvers' wheels are built against one Pinocchio (4.0.0 for crocoddyl
3.2.1 and mim-solvers 0.3.0) and ask for ``libpinocchio`` without a bound, so pip can pair them
with another: with pin 4.1 the first ``ResidualModelControlGrav`` raises a MemoryError or the
first solve is a segmentation fault, which no ``try`` in this process can catch. So before the
``mpc`` law or ``--trajectory optimal`` imports either library, :func:`require_crocoddyl` runs :data:`PROBE` (a 2-DOF
pendulum, a control-about-gravity and a state cost, five knots, Box-FDDP and CSQP) in a child
Python; a crash or a wrong answer there is one :class:`~stack.errors.DependencyError` naming
the installed versions. The outcome is cached for the process.
"""

from __future__ import annotations

import subprocess
import sys
from functools import lru_cache
from importlib import metadata

from stack.errors import DependencyError

PACKAGES = ("pin", "libpinocchio", "crocoddyl", "libcrocoddyl", "mim-solvers")
BUILT_WITH = "4.0"  # the Pinocchio (major.minor) crocoddyl's and mim-solvers' wheels are built on
TIMEOUT = 120.0  # [s] for the child (imports included)

# the child's program: it prints one line "ok <cost>" or exits non-zero (or dies of a signal)
PROBE = """
import numpy as np, pinocchio as pin, crocoddyl, mim_solvers
model = pin.Model()
parent = 0
for i in range(2):
    parent = model.addJoint(parent, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0, 0, -0.5 * (i > 0)])), f"j{i}")
    model.appendBodyToJoint(parent, pin.Inertia.FromSphere(1.0, 0.05), pin.SE3(np.eye(3), np.array([0, 0, -0.5])))
state = crocoddyl.StateMultibody(model)
actuation = crocoddyl.ActuationModelFull(state)
x0 = np.array([0.3, -0.2, 0.0, 0.0])
def knot(dt):
    costs = crocoddyl.CostModelSum(state)
    costs.addCost("u", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControlGrav(state)), 1e-3)
    costs.addCost("x", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelState(state, np.zeros(4))), 1.0)
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
    iam = crocoddyl.IntegratedActionModelEuler(dam, dt)
    iam.u_lb, iam.u_ub = -np.full(2, 50.0), np.full(2, 50.0)
    return iam
problem = crocoddyl.ShootingProblem(x0, [knot(0.01) for _ in range(5)], knot(0.0))
solver = crocoddyl.SolverBoxFDDP(problem)
assert solver.solve([x0] * 6, problem.quasiStatic([x0] * 5), 20), "Box-FDDP did not converge"
csqp = mim_solvers.SolverCSQP(problem)
csqp.solve([x0] * 6, problem.quasiStatic([x0] * 5), 20)
assert np.isfinite(solver.cost) and np.isfinite(csqp.cost), "a cost is not finite"
print("ok", solver.cost)
"""


def versions() -> dict[str, str]:
    """The installed version of each of :data:`PACKAGES` (read without importing them)."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _describe(found: dict[str, str]) -> str:
    return ", ".join(f"{name} {found[name]}" for name in PACKAGES)


@lru_cache(maxsize=1)
def require_crocoddyl() -> str:
    """Check once per process that crocoddyl and mim-solvers solve a tiny problem with this
    Pinocchio (in a child process, see the module docstring); returns the versions line.
    Raises DependencyError, one line naming the versions and the cure, otherwise."""
    found = versions()
    missing = [name for name in ("crocoddyl", "mim-solvers") if found[name] == "not installed"]
    if missing:
        raise DependencyError(
            f"model predictive control and optimal trajectories need "
            f"{' and '.join(missing)}: pip install 'crocoddyl==3.2.1' "
            f"'mim-solvers==0.3.0' 'pin=={BUILT_WITH}.*' (found {_describe(found)})")
    try:
        done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                              timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        raise DependencyError(f"a test solve of crocoddyl took over {TIMEOUT:g} s "
                              f"({_describe(found)})") from None
    if done.returncode != 0 or not done.stdout.startswith("ok"):
        if done.returncode < 0:
            how = f"killed by signal {-done.returncode}"
        else:
            lines = (done.stderr or done.stdout).strip().splitlines()
            how = lines[-1] if lines else f"exit status {done.returncode}"
        raise DependencyError(
            f"crocoddyl failed a test solve ({how}) with {_describe(found)}: its wheels are "
            f"built against Pinocchio {BUILT_WITH}.x; pip install 'pin=={BUILT_WITH}.*' "
            f"'libpinocchio=={BUILT_WITH}.*'")
    return _describe(found)


def solvers():
    """(crocoddyl, mim_solvers), imported once :func:`require_crocoddyl` has passed (crocoddyl
    first: it loads the boost libraries mim_solvers needs)."""
    require_crocoddyl()
    import crocoddyl
    import mim_solvers

    return crocoddyl, mim_solvers
