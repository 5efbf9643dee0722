"""The mpc law's benchmark figures: its step against the bare crocoddyl solve of its problem.

:func:`mpc_floor` is the floor of the law's row in the control-latency table: one iteration
of the same crocoddyl solver on the law's own problem (its references and x0 as the law
set them), from the plan the law holds, called directly (no reference preview, no warm-start
shift, no record). :func:`mpc_step` measures µs per step of the law and of that floor at a
state, for docs/mpc.md's figures; :func:`loop_floor` measures them along the 1 kHz closed
loop, each step beside the bare solve of the very problem it solved. :func:`iteration_parts`
splits one Box-FDDP iteration of the Panda's problem into its parts (the least an iteration
costs), and :func:`filing_yardstick` re-times issue 28's own pre-filing measure, so a run's
figures can be read against the machine's speed at the time.
"""

from __future__ import annotations

import time

import numpy as np


def bare_solver(controller):
    """A second solver of ``controller``'s class on its own problem, with CSQP's settings as
    the law's (the floor's solver: its solves are the bare crocoddyl or mim-solvers calls)."""
    solver = type(controller.mpc.solver)(controller.mpc.problem)
    for name in ("max_qp_iters", "termination_tolerance"):  # CSQP's settings, as the law's
        if hasattr(solver, name):
            setattr(solver, name, getattr(controller.mpc.solver, name))
    return solver


def mpc_floor(controller, q, v, ref):
    """A callable: the bare solve of ``controller``'s problem (see the module docstring);
    None for a law that is not the mpc law."""
    if not hasattr(controller, "mpc"):
        return None
    controller.compute(0.0, q, v, ref)  # (the first solve: the problem set up, a plan held)
    solver = bare_solver(controller)
    xs = [x.copy() for x in controller.mpc.solver.xs]
    us = [u.copy() for u in controller.mpc.solver.us]
    return lambda: solver.solve(xs, us, controller.iters, False)


def mpc_step(controller, q, v, ref, number: int = 200) -> dict:
    """Median µs of the law's step (each a solve at ``every`` = 1) and of its floor."""
    floor = mpc_floor(controller, q, v, ref)
    times = {"ours_us": [], "floor_us": []}
    dt = controller.dt or 1e-3
    for k in range(number):
        start = time.perf_counter()
        controller.compute((k + 1) * dt, q, v, ref)
        times["ours_us"].append((time.perf_counter() - start) * 1e6)
        start = time.perf_counter()
        floor()
        times["floor_us"].append((time.perf_counter() - start) * 1e6)
    out = {key: float(np.median(values)) for key, values in times.items()}
    out["ratio"] = out["ours_us"] / out["floor_us"]
    return out


# (arm, preset, solver): the presets' horizons (25 knots) and limits; Panda with both solvers,
# and with CSQP on obstacle-panda-circle: its sphere's distance constraints (the pairs its path
# brings near, stack.controllers.mpc.distance) beside the torque, velocity and position ones
CASES = (("two_link_report", "mpc-e6", "fddp"), ("ur5", "mpc-ur5-reach", "fddp"),
         ("panda", "mpc-panda-circle", "fddp"), ("panda", "mpc-panda-circle", "csqp"),
         ("panda", "obstacle-panda-circle", "csqp"))


def mpc_figures(number: int = 200, loop_duration: float = 1.0) -> dict:
    """``scripts/bench.py --only mpc``: µs per MPC step (one solve, one iteration) at each
    preset's start state beside the bare crocoddyl solve of the same problem; the Panda's
    closed loop at 1 kHz (``loop_duration`` [s] of mpc-panda-circle, :data:`LOOPS`): its
    real-time factor; its steps in that loop against the bare solve of each step's own
    problem (:func:`loop_floor`); and obstacle-panda-circle's whole run
    (:func:`obstacle_loop`)."""
    from stack.presets import preset
    from stack.scenario import build

    steps = []
    for arm, name, solver in CASES:
        setup = build(preset(name).replace(controller="mpc", mpc_solver=solver))
        c = setup.controller
        c.reset(setup.scenario.dt)
        ref = setup.reference.at(0)
        row = mpc_step(c, setup.q0, setup.v0, ref, number=number)
        steps.append(dict(arm=arm, preset=name, solver=solver, horizon=c.horizon,
                          knot_dt=c.knot_dt, pairs=len(c.constrained or ()), **row))
    loops = [panda_loop(solver, every, loop_duration) for solver, every in LOOPS]
    floors = [loop_floor(solver, loop_duration, filter) for solver in ("fddp", "csqp")
              for filter in ("qp", "none")]
    return {"steps": steps, "loops": loops, "loop_floors": floors,
            "obstacle_loop": obstacle_loop(), "iteration": iteration_parts(number),
            "yardstick": filing_yardstick(number)}


def _median_us(call, number: int) -> float:
    times = []
    for _ in range(number):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e6)


def iteration_parts(number: int = 200) -> dict:
    """The parts of one Box-FDDP iteration of mpc-panda-circle's problem (the law's own, 25
    knots, at the preset's start after the law's first solve), each called directly on a
    second solver [µs, medians]: the knots' values and derivatives (the solver's ``calcDiff``:
    crocoddyl's ``calc`` and ``calcDiff`` of every knot, as a solve's first iteration does
    them), the backward pass, one forward pass at the full step (a line-search trial), and
    ``one_iteration_us``, their sum: the least any iteration costs, before its line search's
    further trials."""
    import crocoddyl

    from stack.presets import preset
    from stack.scenario import build

    setup = build(preset("mpc-panda-circle").replace(controller="mpc", mpc_solver="fddp"))
    law = setup.controller
    law.reset(setup.scenario.dt)
    law.compute(0.0, setup.q0, setup.v0, setup.reference.at(0))
    problem = law.mpc.problem
    solver = crocoddyl.SolverBoxFDDP(problem)
    solver.setCandidate([x.copy() for x in law.mpc.solver.xs],
                        [u.copy() for u in law.mpc.solver.us], False)
    out = dict(arm="panda", preset="mpc-panda-circle", solver="fddp",
               horizon=len(problem.runningModels),
               derivatives_us=_median_us(solver.calcDiff, number),
               backward_us=_median_us(solver.backwardPass, number),
               trial_us=_median_us(lambda: solver.forwardPass(1.0), number))
    out["one_iteration_us"] = out["derivatives_us"] + out["backward_us"] + out["trial_us"]
    return out


# issue 28's own measure before it was filed, "Panda reaching, one warm-started iteration":
# FDDP at 25 knots took 0.32 ms on this machine then (its costs rebuilt here as a yardstick)
FILED_REACH_US = 320.0


def filing_yardstick(number: int = 200) -> dict:
    """A stand-in for the measure issue 28 quotes from before its filing (FDDP, 25 knots of
    10 ms, Panda reaching: 0.32 ms a warm-started iteration, :data:`FILED_REACH_US`): the
    Panda from the mpc-panda-circle start toward a point 0.1 m away, costs 1e3 ‖p − p*‖² of
    the tracked frame, 1e-1 ‖x ⊖ x_start‖², 1e-3 ‖u‖², solved to convergence and then timed
    one iteration at a time from that plan [µs, median]; ``converged``: that plan met FDDP's
    stop, and ``apart_after``: the timed iterations moved its controls by at most that [N·m].
    ``scale`` is this run's time over the filed one: the machine's speed now against then,
    to read the other rows by."""
    import crocoddyl
    import pinocchio as pin

    from stack.presets import preset
    from stack.scenario import build

    setup = build(preset("mpc-panda-circle"))
    model, frame = setup.robot.model, setup.task.frame_id
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    x0 = np.concatenate([setup.q0, np.zeros(model.nv)])
    data = model.createData()
    pin.framesForwardKinematics(model, data, setup.q0)
    goal = data.oMf[frame].translation + np.array([0.1, 0.0, 0.0])

    def knot(dt):
        costs = crocoddyl.CostModelSum(state, model.nv)
        costs.addCost("goal", crocoddyl.CostModelResidual(
            state, crocoddyl.ResidualModelFrameTranslation(state, frame, goal, model.nv)), 1e3)
        costs.addCost("state", crocoddyl.CostModelResidual(
            state, crocoddyl.ResidualModelState(state, x0, model.nv)), 1e-1)
        if dt > 0:
            costs.addCost("control", crocoddyl.CostModelResidual(
                state, crocoddyl.ResidualModelControl(state, model.nv)), 1e-3)
        return crocoddyl.IntegratedActionModelEuler(
            crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs), dt)

    problem = crocoddyl.ShootingProblem(x0, [knot(0.01) for _ in range(25)], knot(0.0))
    problem.nthreads = 1
    solver = crocoddyl.SolverFDDP(problem)
    converged = solver.solve([x0] * 26, [np.zeros(model.nv)] * 25, 100, False)
    xs, us = [x.copy() for x in solver.xs], [u.copy() for u in solver.us]
    iters = int(solver.iter)
    reach_us = _median_us(lambda: solver.solve(xs, us, 1, False), number)
    return dict(arm="panda", solver="fddp", horizon=25, knot_dt=0.01, reach_us=reach_us,
                filed_us=FILED_REACH_US, scale=reach_us / FILED_REACH_US,
                converged=bool(converged), iters_to_converge=iters,
                apart_after=float(np.abs(np.array(solver.us) - np.array(us)).max()))


# (solver, every): the Panda's 1 kHz loop solving at every control period, and at every 10th
# (the knots' 10 ms) with the Riccati feedback between
LOOPS = (("fddp", 1), ("csqp", 1), ("fddp", 10), ("csqp", 10))


def panda_loop(solver: str, every: int, duration: float) -> dict:
    """``duration`` [s] of mpc-panda-circle at 1 kHz by mpc (``solver``, a solve every
    ``every`` control periods): its real-time factor, simulated time over wall time."""
    from stack.presets import preset
    from stack.scenario import build, simulate_setup

    setup = build(preset("mpc-panda-circle").replace(mpc_solver=solver, dt=0.001,
                                                     duration=duration, mpc_every=every))
    start = time.perf_counter()
    log = simulate_setup(setup)
    wall = time.perf_counter() - start
    simulated = float(log.t[-1] + 0.001)
    return dict(arm="panda", preset="mpc-panda-circle", solver=solver, every=every, dt=0.001,
                simulated_s=simulated, wall_s=wall, real_time_factor=simulated / wall)


def loop_floor(solver: str, duration: float, filter: str = "qp") -> dict:
    """``duration`` [s] of mpc-panda-circle at 1 kHz, a solve every period: each real-time
    step of the law (from its record, ``mpc_step_us``; the first, cold solve left out) beside
    the bare solve of the very problem that step solved, called directly after it: the same
    x0, references and initial guess (the law's shifted plan, ``MPC.last_guess``), one
    iteration, a second solver of the same class (:func:`bare_solver`). Medians [µs] and the
    step's ratio to the floor, and ``floor_apart``: the largest difference of the floor's
    controls from the law's [N·m] (the same problem solved twice: 0 up to rounding);
    ``kept``: the share of the timed bare solves whose line search accepted no step (the plan
    left exactly as its initial guess), and the median µs of those and of the others;
    ``filter="none"``: the law without its limit filter (the plan's command as it is).
    (The start-state rows of :func:`mpc_step` re-solve one held plan; this is the floor of
    the steps the law takes in its loop.)"""
    from stack.presets import preset
    from stack.scenario import build, simulate_setup

    setup = build(preset("mpc-panda-circle").replace(mpc_solver=solver, dt=0.001,
                                                     duration=duration, mpc_every=1,
                                                     mpc_filter=filter))
    law = setup.controller
    law_solver, twin = law.solver, bare_solver(law)
    compute, floor_us, apart, kept = law.compute, [], [0.0], []

    def step(t, q, v, ref):
        u = compute(t, q, v, ref)  # (a solve at every step: mpc_every 1)
        xs, us, iters = law.last_guess()  # every solve, the first too: CSQP's ADMM carries
        start = time.perf_counter()  # its duals from one solve to the next
        twin.solve(xs, us, iters, False)
        if iters == law.iters:  # (the first, cold solve not timed)
            floor_us.append((time.perf_counter() - start) * 1e6)
            kept.append(all(np.array_equal(a, b) for a, b in zip(twin.us, us)))
        plan = np.array(law_solver.us)  # the law's plan, its solver's still
        apart[0] = max(apart[0], float(np.abs(np.array(twin.us) - plan).max()))
        return u

    law.compute = step
    simulate_setup(setup)
    if law.solver is not law_solver:
        raise RuntimeError("the mpc law replaced its solver during the run: no floor measured")
    record = law.record.arrays()
    step_us = np.asarray(record["mpc_step_us"], dtype=float)[1:]
    solve_us = np.asarray(record["mpc_solve_us"], dtype=float)[1:]
    out = dict(arm="panda", preset="mpc-panda-circle", solver=solver, filter=filter,
               dt=0.001, steps=len(step_us), step_us=float(np.median(step_us)),
               solve_us=float(np.median(solve_us)), floor_us=float(np.median(floor_us)),
               floor_apart=apart[0])
    out["ratio"] = out["step_us"] / out["floor_us"]
    kept, floor = np.array(kept, dtype=bool), np.array(floor_us)
    out["kept"] = float(kept.mean()) if kept.size else float("nan")
    out["kept_us"] = float(np.median(floor[kept])) if kept.any() else float("nan")
    out["moved_us"] = float(np.median(floor[~kept])) if (~kept).any() else float("nan")
    return out


def obstacle_loop(duration: float | None = None) -> dict:
    """The whole closed-loop run of obstacle-panda-circle by mpc with CSQP (its sphere's pairs
    constrained at every knot, issue 29): the law's own solves and steps over the run, from
    its record (``mpc_solve_us``, ``mpc_step_us``): medians, 90th percentiles and the share
    within 5 ms, and the loop's rate, steps over the simulation's wall time [Hz]."""
    from stack.presets import preset
    from stack.scenario import build, simulate_setup

    scenario = preset("obstacle-panda-circle").replace(controller="mpc", mpc_solver="csqp")
    if duration is not None:
        scenario = scenario.replace(duration=duration)
    setup = build(scenario)
    start = time.perf_counter()
    log = simulate_setup(setup)
    wall = time.perf_counter() - start
    out = dict(preset="obstacle-panda-circle", solver="csqp", dt=setup.scenario.dt,
               steps=len(log.t), pairs=len(setup.controller.constrained or ()),
               rate_hz=len(log.t) / wall)
    solved = np.asarray(log.diagnostics["mpc_solved"]) > 0
    for key in ("solve", "step"):
        us = np.asarray(log.diagnostics[f"mpc_{key}_us"], dtype=float)[solved]
        out[f"{key}_median_us"] = float(np.median(us))
        out[f"{key}_p90_us"] = float(np.percentile(us, 90))
        out[f"{key}_within_5ms"] = float(np.mean(us <= 5000.0))
    return out


def format_mpc(results: dict) -> list[str]:
    """The mpc block's text table."""
    lines = ["", "mpc: µs per step (one solve of one iteration) against the bare crocoddyl "
             "solve of the same problem (medians)"]
    for r in results["steps"]:
        pairs = f" + {r['pairs']} pairs" if r.get("pairs") else ""
        lines.append(f"{r['arm']:16s} {r['preset']:21s} {r['solver']:5s}{pairs} N "
                     f"{r['horizon']:3d} × {r['knot_dt'] * 1e3:4.0f} ms  ours "
                     f"{r['ours_us']:9.1f}  floor {r['floor_us']:9.1f}  ratio {r['ratio']:5.2f}")
    for loop in results["loops"]:
        lines.append(f"closed loop, Panda at 1 kHz, mpc ({loop['solver']}, a solve every "
                     f"{loop['every']:2d} periods): {loop['simulated_s']:.2f} s simulated in "
                     f"{loop['wall_s']:.2f} s: real-time factor {loop['real_time_factor']:.2f}")
    for f in results.get("loop_floors", ()):
        lines.append(f"closed loop, Panda at 1 kHz, mpc ({f['solver']}, a solve every period, "
                     f"filter {f['filter']}), "
                     f"{f['steps']} steps: step {f['step_us']:.0f} µs, its solve "
                     f"{f['solve_us']:.0f}, the bare solve of the same problem "
                     f"{f['floor_us']:.0f}: ratio {f['ratio']:.2f} (medians; its controls "
                     f"{f['floor_apart']:.1e} N·m from the law's); the bare solve kept its "
                     f"guess (no step accepted) on {100 * f['kept']:.0f} %, "
                     f"{f['kept_us']:.0f} µs against {f['moved_us']:.0f}")
    it = results.get("iteration")
    if it:
        lines.append(f"one Box-FDDP iteration of {it['preset']}'s problem ({it['horizon']} "
                     f"knots), its parts: the knots' values and derivatives "
                     f"{it['derivatives_us']:.0f} µs, backward pass {it['backward_us']:.0f}, "
                     f"one line-search trial {it['trial_us']:.0f}: "
                     f"{it['one_iteration_us']:.0f} µs before further trials (medians)")
    y = results.get("yardstick")
    if y:
        lines.append(f"yardstick, issue 28's Panda reaching (fddp, {y['horizon']} knots, one "
                     f"warm-started iteration): {y['reach_us']:.0f} µs, {y['filed_us']:.0f} "
                     f"when filed: this machine ×{y['scale']:.2f} the filing's time")
    o = results.get("obstacle_loop")
    if o:
        lines.append(f"closed loop, {o['preset']} by mpc ({o['solver']}, {o['pairs']} pairs), "
                     f"{o['steps']} steps: solve median {o['solve_median_us']:.0f} µs (p90 "
                     f"{o['solve_p90_us']:.0f}, {100 * o['solve_within_5ms']:.1f} % ≤ 5 ms), "
                     f"step median {o['step_median_us']:.0f} µs (p90 {o['step_p90_us']:.0f}, "
                     f"{100 * o['step_within_5ms']:.1f} % ≤ 5 ms); the loop with its plant "
                     f"{o['rate_hz']:.0f} Hz")
    return lines
