"""Benchmarks of the QP laws (``scripts/bench.py``): µs per step beside the bare ProxQP solve
of the same matrices and beside the unconstrained law, and closed-loop runs of the limits
presets. Figures only; nothing here is a test."""

from __future__ import annotations

import time

import numpy as np

from stack.bench.timing import best_times
from stack.controllers.dense_qp import DenseQP
from stack.controllers.registry import make_controller
from stack.model.limits import JointLimits
from stack.model.robot import load_robot
from stack.presets import preset
from stack.reference import Reference
from stack.scenario import build, law_inputs, simulate_setup
from stack.task_space import TaskSpace

UNCONSTRAINED = {"qp-computed-torque": "computed-torque",
                 "qp-inverse-dynamics": "operational-space",
                 "qp-resolved-rate": "resolved-rate"}
# the targets: qp-inverse-dynamics on Panda ≤ 60 µs a step and ≤ 2× its bare solve
QP_TARGETS = {("panda", "qp-inverse-dynamics"): (60.0, 2.0)}


def _bare(problems) -> list:
    """Callables solving each problem again on a QP object of its own (warm-started after
    the first call, as the law's are)."""
    calls = []
    for p in problems:
        n = len(p.x)
        n_eq = 0 if p.A is None else p.A.shape[0]
        n_in = 0 if p.C is None else p.C.shape[0]
        solver = DenseQP(n, n_eq, n_in)
        calls.append(lambda s=solver, p=p: s.solve(p.H, p.g, p.A, p.b, p.C, p.l, p.u, p.lb,
                                                   p.ub))
    return calls


def qp_latency(arms=("two_link", "ur5", "panda"), number=1000) -> list[dict]:
    """Per arm and QP law, µs per step at a state where the limits bind (torque limits × 0.05,
    a reference 0.5 rad or 0.3 m away) and at one where none does, beside the bare ProxQP
    solve of the bound step's matrices (taken from the Python body, which keeps them) and the
    unconstrained law on the same state. The laws run on their default backend (the compiled
    kernel where one is built)."""
    rows = []
    for arm in arms:
        robot = load_robot(arm)
        task = TaskSpace(robot)
        q, v = robot.home + 0.05, np.full(robot.nv, 0.1)
        x = task.x(q)
        zero_m = np.zeros(task.m)
        near = Reference(q, v, np.zeros(robot.nv), x + 0.005, zero_m, zero_m)
        far = Reference(q + 0.5, v, np.full(robot.nv, 5.0), x + 0.3, zero_m, zero_m)
        for name, classic_name in UNCONSTRAINED.items():
            gains = {"kp": 100.0} if name == "qp-resolved-rate" else {"kp": 400.0, "kd": 40.0}
            tight = JointLimits.of(robot, scale=0.05)
            bound = make_controller(name, robot, task, limits=tight, **gains)
            twin = make_controller(name, robot, task, limits=tight, backend="python", **gains)
            free = make_controller(name, robot, task, **gains)
            classic = make_controller(classic_name, robot, task, **gains)
            for c in (bound, twin, free, classic):
                c.reset(1e-3)
            twin.step(0.0, q, v, far)
            problems = list(twin.solved)
            bare = _bare(problems)

            def bare_all(bare=bare):
                for f in bare:
                    f()

            times = best_times([lambda c=bound, q=q, v=v, r=far: c.step(0.0, q, v, r),
                                bare_all if bare else (lambda: None),
                                lambda c=free, q=q, v=v, r=near: c.step(0.0, q, v, r),
                                lambda c=classic, q=q, v=v, r=near: c.step(0.0, q, v, r)],
                               number)
            ours, floor, free_us, classic_us = times
            target, ratio_target = QP_TARGETS.get((arm, name), (None, None))
            rows.append({"arm": arm, "nv": robot.nv, "controller": name, "qps": len(problems),
                         "backend": bound.backend,
                         "bound_us": ours, "bare_solve_us": floor if bare else float("nan"),
                         "ratio": ours / floor if bare else float("nan"),
                         "free_us": free_us, "classic": classic_name,
                         "classic_us": classic_us, "target_us": target,
                         "ratio_target": ratio_target})
    return rows


def _time_each(step, states) -> np.ndarray:
    """µs of each call of ``step`` on the recorded states, in order."""
    out = np.empty(len(states))
    for k, (t, q, v, ref) in enumerate(states):
        start = time.perf_counter()
        step(t, q, v, ref)
        out[k] = (time.perf_counter() - start) * 1e6
    return out


def qp_along_runs(names=("limits-ur5-circle", "limits-panda-circle", "limits-panda-joint"),
                  duration=None) -> list[dict]:
    """The QP laws on every state of a limits preset's run (10 s at 2 ms): µs per step over
    all steps and over the steps where a constraint binds, beside the bare ProxQP solves of
    those steps' matrices (the Python body's, re-solved in order on a fresh warm-started QP,
    as the law solves them), the solve alone as the law times it (``qp_solve_us``) and the
    unconstrained law on the same states. Unlike :func:`qp_latency`'s single state, the
    solver's iterations are those of a real run."""
    rows = []
    for name in names:
        scenario = preset(name)
        if duration is not None:
            scenario = scenario.replace(duration=duration)
        states = law_inputs(scenario)
        twin = build(scenario.replace(backend="python")).controller
        law = build(scenario).controller
        classic = build(scenario.replace(controller=UNCONSTRAINED[scenario.controller])).controller
        for c in (twin, law, classic):
            c.reset(scenario.dt)
        # one pass each, so that no pass runs in the caches of another
        problems = []
        for t, q, v, ref in states:
            twin.step(t, q, v, ref)
            problems.append(list(twin.solved))
        law_us = _time_each(law.step, states)
        classic_us = _time_each(classic.step, states)
        solvers: dict[tuple, DenseQP] = {}
        bare_us = np.zeros(len(states))
        for k, solved in enumerate(problems):
            for p in solved:
                key = (len(p.x), p.C.shape[0])
                solver = solvers.setdefault(key, DenseQP(len(p.x), 0, p.C.shape[0]))
                start = time.perf_counter()
                solver.solve(p.H, p.g, p.A, p.b, p.C, p.l, p.u, p.lb, p.ub)
                bare_us[k] += (time.perf_counter() - start) * 1e6
        record = law.diagnostics()
        bound = record["qp_status"] > 0
        target, ratio_target = QP_TARGETS.get((scenario.robot, scenario.controller), (None, None))
        rows.append({
            "preset": name, "arm": scenario.robot, "controller": scenario.controller,
            "backend": law.backend, "steps": len(states), "bound_share": float(bound.mean()),
            "us_per_step": float(law_us.mean()), "bound_us": float(law_us[bound].mean()),
            "bare_solve_us": float(bare_us[bound].mean()),
            "ratio": float(law_us[bound].mean() / bare_us[bound].mean()),
            "solve_in_law_us": float(record["qp_solve_us"][bound].mean()),
            "ratio_to_solve_in_law": float(law_us[bound].mean()
                                           / record["qp_solve_us"][bound].mean()),
            "iterations": float(record["qp_iterations"][bound].mean()),
            "classic": UNCONSTRAINED[scenario.controller],
            "classic_us": float(classic_us.mean()), "target_us": target,
            "ratio_target": ratio_target})
    return rows


def _target(r: dict) -> str:
    return f"≤{r['target_us']:g} µs, ≤{r['ratio_target']:g}×" if r["target_us"] else ""


def _missed(r: dict, *ratios: str) -> bool:
    """A row with a target whose bound-step µs or one of ``ratios`` is over it."""
    return bool(r["target_us"]) and (r["bound_us"] > r["target_us"] or any(
        r[key] > r["ratio_target"] for key in ratios))


def format_along(rows: list[dict]) -> list[str]:
    lines = ["", "QP laws along the limits presets' runs (10 s at 2 ms; 2 s with --quick) [µs per "
             "step]: all steps, "
             "the steps where a constraint binds, the bare ProxQP solves of those steps (called "
             "from Python) and the ratio, the solve as the law times it (in C++ on the compiled "
             "backend) and the ratio, ProxQP iterations, the unconstrained law",
             f"{'preset':20s} {'backend':8s} {'bound':>6s} {'all':>7s} {'bound':>7s} "
             f"{'bare':>7s} {'ratio':>6s} {'solve':>7s} {'ratio':>6s} {'iter':>5s} "
             f"{'classic':>8s}  target"]
    for r in rows:
        lines.append(f"{r['preset']:20s} {r['backend']:8s} {r['bound_share']:6.0%} "
                     f"{r['us_per_step']:7.1f} {r['bound_us']:7.1f} {r['bare_solve_us']:7.1f} "
                     f"{r['ratio']:6.2f} {r['solve_in_law_us']:7.1f} "
                     f"{r['ratio_to_solve_in_law']:6.2f} {r['iterations']:5.1f} "
                     f"{r['classic_us']:8.1f}  {_target(r)}")
    missed = [r["preset"] for r in rows if _missed(r, "ratio", "ratio_to_solve_in_law")]
    if rows:
        lines.append("every row within its targets (on the steps where a constraint binds)"
                     if not missed else "over target: " + ", ".join(missed))
    return lines


def preset_runs(names=("limits-ur5-circle", "limits-panda-circle", "limits-panda-joint"),
                repeats=3) -> list[dict]:
    """The limits presets: µs per step of the whole closed loop (law, plant, RK4) with the QP
    law and with its classic counterpart (best of ``repeats``), and the QP's solve record."""
    rows = []
    for name in names:
        base = preset(name)
        classic = UNCONSTRAINED[base.controller]
        for law in (base.controller, classic):
            setup = build(base.replace(controller=law))
            best, log = np.inf, None
            for _ in range(repeats):
                log = simulate_setup(setup)
                best = min(best, log.wall_time)
            m = log.metrics()
            tracked = m["task"] if "task" in m else m["joint"]
            rows.append({"preset": name, "controller": law, "steps": len(log.t),
                         "us_per_step": best / len(log.t) * 1e6, "rms": tracked["rms"],
                         "saturated_time": m["saturated_time"],
                         "limits": m["limits"], "solver": log.diagnostics_summary})
    return rows


def format_qp(latency: list[dict], runs: list[dict]) -> list[str]:
    lines = ["", "QP laws at one state [µs per step]: where limits bind, the bare ProxQP solve "
             "of the same matrices, where none binds, and the unconstrained law on the same "
             "state",
             f"{'arm':9s} {'controller':20s} {'backend':8s} {'bound':>8s} {'bare':>8s} "
             f"{'ratio':>6s} {'free':>8s} {'classic':>8s}  target"]
    for r in latency:
        lines.append(f"{r['arm']:9s} {r['controller']:20s} {r['backend']:8s} {r['bound_us']:8.1f} "
                     f"{r['bare_solve_us']:8.1f} {r['ratio']:6.2f} {r['free_us']:8.1f} "
                     f"{r['classic_us']:8.1f}  {_target(r)}")
    missed = [f"{r['arm']}/{r['controller']}" for r in latency if _missed(r, "ratio")]
    if latency:
        lines.append("every QP row within its targets" if not missed
                     else "over target: " + ", ".join(missed))
    if runs:
        lines += ["", "limits presets, whole closed loop (law + plant, RK4) [µs per step]",
                  f"{'preset':20s} {'controller':20s} {'µs/step':>8s} {'rms':>9s} "
                  f"{'saturated':>9s} {'pos. excess':>11s} {'vel. excess':>11s}"]
        for r in runs:
            lim = r["limits"]
            lines.append(f"{r['preset']:20s} {r['controller']:20s} {r['us_per_step']:8.1f} "
                         f"{r['rms']:9.4g} {r['saturated_time']:9.3f} "
                         f"{lim['position']['max_excess']:11.4g} "
                         f"{lim['velocity']['max_excess']:11.4g}")
    return lines


def resolved_rate_vs_pink(arms=("ur5", "panda"), number=300, dt=0.01) -> list[dict]:
    """qp-resolved-rate beside pink's ``solve_ik`` (ProxQP through qpsolvers, eps_abs 1e-12)
    on the same arm, task, limits and state (``tests/test_qp_pink.py`` holds them to the same
    q̇): a target 2 cm away (no bound active) and one 20 cm away at Kp = 100 (velocity bounds
    active). pink's time includes its kinematics (``Configuration.update``), as ours does.
    Empty when pink is not installed (it is a test extra)."""
    try:
        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import Task
    except ImportError:
        return []
    import pinocchio as pin

    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    class WorldPosition(Task):
        def __init__(self, frame_id, target, gain):
            super().__init__(cost=None, gain=gain, lm_damping=0.0)
            self.frame_id, self.target = frame_id, target

        def compute_error(self, configuration):
            return configuration.data.oMf[self.frame_id].translation - self.target

        def compute_jacobian(self, configuration):
            return pin.computeFrameJacobian(configuration.model, configuration.data,
                                            configuration.q, self.frame_id, lwa)[:3]

        def __repr__(self):
            return f"WorldPosition(frame {self.frame_id})"

    rows = []
    for arm in arms:
        robot = load_robot(arm)
        task = TaskSpace(robot)
        q = robot.home.copy()
        direction = np.array([1.0, -1.0, 1.0]) / np.sqrt(3.0)
        for label, kp, distance in (("free", 4.0, 0.02), ("velocity bound", 100.0, 0.2)):
            c = make_controller("qp-resolved-rate", robot, task, kp=kp)
            c.reset(dt)
            x_d = task.x(q) + distance * direction
            zero = np.zeros(robot.nv)
            ref = Reference(q, zero, zero, x_d, np.zeros(3), np.zeros(3))
            model = robot.model.copy()
            model.lowerPositionLimit = c.kept.q_min.copy()
            model.upperPositionLimit = c.kept.q_max.copy()
            model.velocityLimit = c.kept.v_max.copy()
            conf = pink.Configuration(model, model.createData(), q)
            limits = [ConfigurationLimit(model, config_limit_gain=1.0), VelocityLimit(model)]
            target = WorldPosition(task.frame_id, x_d, gain=kp * dt)

            def pink_step(conf=conf, target=target, limits=limits, c=c, q=q):
                conf.update(q)
                return pink.solve_ik(conf, [target], dt, solver="proxqp", damping=c.damping,
                                     limits=limits, eps_abs=1e-12, eps_rel=0.0)

            ours = c.step(0.0, q, zero, ref)
            gap = float(np.abs(ours - pink_step()).max())
            t_ours, t_pink = best_times([lambda c=c, q=q, z=zero, r=ref: c.step(0.0, q, z, r),
                                         pink_step], number)
            rows.append({"arm": arm, "state": label, "ours_us": t_ours, "pink_us": t_pink,
                         "ratio": t_ours / t_pink, "max_qdot_gap": gap})
    return rows


def format_pink(rows: list[dict]) -> list[str]:
    if not rows:
        return ["", "qp-resolved-rate vs pink: pink not installed (pip install pin-pink)"]
    lines = ["", "qp-resolved-rate vs pink.solve_ik, same problem [µs per step] (target: ours "
             "no slower)", f"{'arm':7s} {'state':15s} {'ours':>8s} {'pink':>8s} {'ratio':>6s} "
             f"{'|Δq̇| max':>10s}"]
    for r in rows:
        lines.append(f"{r['arm']:7s} {r['state']:15s} {r['ours_us']:8.1f} {r['pink_us']:8.1f} "
                     f"{r['ratio']:6.2f} {r['max_qdot_gap']:10.2g}")
    slower = [f"{r['arm']}/{r['state']}" for r in rows if r["ratio"] > 1.0]
    lines.append("ours no slower than pink on every row" if not slower
                 else "slower than pink: " + ", ".join(slower))
    return lines
