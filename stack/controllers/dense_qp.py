"""One ProxQP dense QP of fixed size, warm-started, and ProxQP's settings for the QP laws
(:mod:`stack.controllers.qp`), the mpc law's limit filter and their benches. The kernels' QPs
(``kernels/qp.cpp``) are the same solver with the same settings, copied from here
(``QPLaw.kernel_params``)."""

from __future__ import annotations

from stack.controllers.qp_problem import Problem

EPS_ABS = 1e-10  # ProxQP's absolute tolerance on the KKT residuals
# ProxQP's primal-infeasibility threshold: its default (1e-4) declared the (always feasible)
# relaxed QP infeasible on Panda states where the multipliers were large
EPS_PRIMAL_INF = 1e-9
# ProxQP's proximal parameter ρ, below the smallest curvature a cost has (a redundant arm's
# posture weight, 1e-6 tr(JᵀJ)): at its default (1e-6) the proximal term dominated that
# curvature and a solve took 12–3000 iterations on the Panda fast circle, at 1e-9 3–27
RHO = 1e-9
MAX_ITER = 200  # ProxQP outer iterations before a solve counts as failed
MAX_ITER_IN = 200  # and inner iterations per outer one


class DenseQP:
    """One ProxQP dense QP of fixed size (n variables, n_eq equality rows, n_in inequality
    rows and a box on x), set up at its first solve and warm-started from the last after.
    A solve that fails is retried once cold, on a new ProxQP problem (:meth:`solve`)."""

    def __init__(self, n: int, n_eq: int, n_in: int):
        self.shape = (n, n_eq, n_in)
        self.qp = self._new()
        self.ready = False

    def _new(self):
        import proxsuite

        # PrimalDualLDLT always: ProxQP's automatic choice takes PrimalLDLT once the rows are
        # more than about twice the variables (collision rows on the Panda: 7 or more), and
        # on obstacle-panda-circle's collision-row QPs, replayed in the order qp-inverse-dynamics
        # met them, that took 4080 iterations and 35 ms where PrimalDualLDLT took 1855 and
        # 17 ms, with three warm starts failing against none (measured); the QPs without
        # collision rows are PrimalDualLDLT by the automatic choice already
        qp = proxsuite.proxqp.dense.QP(*self.shape, True,
                                       dense_backend=proxsuite.proxqp.dense.DenseBackend.PrimalDualLDLT)
        settings = qp.settings
        settings.eps_abs, settings.eps_rel = EPS_ABS, 0.0
        settings.eps_primal_inf = EPS_PRIMAL_INF
        settings.default_rho = RHO
        settings.max_iter, settings.max_iter_in = MAX_ITER, MAX_ITER_IN
        settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        return qp

    def solve(self, H, g, A, b, C, l, u, lb, ub) -> tuple[Problem, str, int]:
        """Solve; returns (the problem with its solution, ProxQP's status name, iterations).

        A warm start from a distant solution, or the first problem's preconditioner, can fail
        where a cold start succeeds: then once more, on a new ProxQP problem. Not on this one
        re-initialised: ProxQP's ``init`` keeps the failed solve's box multipliers (2e10 on
        the Panda circle of issue 26) and its proximal parameters μ (lowered to 1e-8 as
        solves converge), and a retry from them ran 6356 iterations to fail on a QP that a
        new problem solves in 18."""
        if self.ready:
            self.qp.update(H, g, A, b, C, l, u, lb, ub, update_preconditioner=False)
        else:
            self.qp.init(H, g, A, b, C, l, u, lb, ub)
            self.ready = True
        self.qp.solve()
        r = self.qp.results
        if r.info.status.name != "PROXQP_SOLVED":
            self.qp = self._new()
            self.qp.init(H, g, A, b, C, l, u, lb, ub)
            self.qp.solve()
            r = self.qp.results
        problem = Problem(H, g, A, b, C, l, u, lb, ub, r.x.copy(), r.y.copy(), r.z.copy())
        return problem, r.info.status.name, int(r.info.iter)
