"""Model predictive control on crocoddyl: the ``mpc`` law (:mod:`.law`), its problem
(:mod:`.problem`), options (:mod:`.options`), record (:mod:`.record`) and the check that
crocoddyl runs with this Pinocchio (:mod:`.check`). crocoddyl is imported only when a law
is built, after the check."""

from stack.controllers.mpc.law import MPC
from stack.controllers.mpc.options import SOLVERS

__all__ = ["MPC", "SOLVERS"]
