"""Benchmarks: the project's cost against the bare Pinocchio floor, measured in one run.

Every figure is quoted with its floor and their ratio, measured in the same process, because
the machines are shared and noisy; each timing is the best of ``repeats`` batches (the least
disturbed). Nothing here is a test: ``scripts/bench.py`` prints the table (and writes JSON).
"""

from __future__ import annotations

import json
import os
import platform
import time

import numpy as np
import pinocchio as pin

from stack.bench import ident
from stack.bench.collision import collision_figures, format_collision
from stack.bench.growth import batched, memory_growth
from stack.bench.learning import format_learning, learning_figures
from stack.bench.live import format_live, interactive_figures
from stack.bench.mpc import format_mpc, mpc_figures, mpc_floor
from stack.bench.qp import (
    format_along,
    format_pink,
    format_qp,
    preset_runs,
    qp_along_runs,
    qp_latency,
    resolved_rate_vs_pink,
)
from stack.bench.timing import best_time, best_times, run_time  # noqa: F401 (best_time: the bench API)
from stack.bench.traj import format_traj, retarget_time, toppra_time
from stack.controllers.registry import LAWS, make_controller
from stack.model.robot import load_robot
from stack.presets import preset
from stack.reference import Reference
from stack.scenario import Scenario, build
from stack.sim import simulate
from stack.task_space import LWA, TaskSpace


def _floor_calls(name: str, robot, task: TaskSpace, q, v, ref: Reference):
    """The Pinocchio calls law ``name`` needs, bare (no Python arithmetic); None for a law
    without a floor here (its row then shows ours and its Python body only)."""
    m, d = robot.model, robot.model.createData()
    zero = np.zeros(robot.nv)
    fid = task.frame_id

    def kinematics(qq, vv):
        pin.forwardKinematics(m, d, qq, vv, zero)
        pin.computeFrameJacobian(m, d, qq, fid, LWA)
        pin.updateFramePlacement(m, d, fid)
        pin.getFrameClassicalAcceleration(m, d, fid, LWA)

    redundant = task.m < robot.nv
    calls = {
        "kinematic-open": lambda: ref.v.copy(),
        "kinematic-p": lambda: pin.difference(m, q, ref.q),
        "kinematic-pi": lambda: pin.difference(m, q, ref.q),
        "feed-forward": lambda: pin.rnea(m, d, ref.q, ref.v, ref.a),
        "computed-torque": lambda: pin.rnea(m, d, q, v, ref.a),
        "pd-gravity": lambda: pin.computeGeneralizedGravity(m, d, q),
        "pid-gravity": lambda: pin.computeGeneralizedGravity(m, d, q),
        "resolved-rate": lambda: kinematics(q, zero),
        "task-feed-forward": lambda: (kinematics(ref.q, ref.v), pin.crba(m, d, ref.q),
                                      pin.nonLinearEffects(m, d, ref.q, ref.v)),
        "operational-space": lambda: (kinematics(q, v), pin.crba(m, d, q),
                                      pin.nonLinearEffects(m, d, q, v)),
        "task-pd-gravity": lambda: (kinematics(q, v), pin.computeGeneralizedGravity(m, d, q),
                                    redundant and (pin.crba(m, d, q),
                                                   pin.nonLinearEffects(m, d, q, v))),
        "backstepping": lambda: (kinematics(q, v),
                                 pin.computeJointJacobiansTimeVariation(m, d, q, v),
                                 pin.getFrameJacobianTimeVariation(m, d, fid, LWA),
                                 pin.crba(m, d, q), pin.nonLinearEffects(m, d, q, v)),
    }
    calls["task-pid-gravity"] = calls["task-pd-gravity"]
    calls["learned-computed-torque"] = calls["computed-torque"]  # (r̂: stack.bench.learning)
    # the QP laws: their unconstrained counterparts' Pinocchio calls (the QP block below
    # compares them with the bare ProxQP solve of their matrices)
    calls["qp-computed-torque"] = lambda: (pin.crba(m, d, q), pin.nonLinearEffects(m, d, q, v))
    calls["qp-inverse-dynamics"] = calls["operational-space"]
    calls["qp-resolved-rate"] = calls["resolved-rate"]
    # the adaptive law: two forward passes and one backward pass over the bodies (the
    # kernel's Y θ̂ and Yᵀ s without forming Y), about two rnea calls
    calls["adaptive-computed-torque"] = lambda: (pin.rnea(m, d, q, v + ref.v, ref.a),
                                                 pin.rnea(m, d, q, v - ref.v, ref.a))
    return calls.get(name)


LATENCY_TARGET = 2.0  # every controller within 2× its floor …
LATENCY_TARGET_COMPUTED_TORQUE = 1.5  # … and joint-space computed torque within 1.5×


def latency_target(controller: str) -> float:
    """The ratio to its floor a law's row should stay within (inf: none in this table; the QP
    laws' targets are in :func:`qp_latency`'s block)."""
    if controller.startswith("qp-") or controller in ("mpc", "learned-computed-torque"):
        return float("inf")  # (the learned law's targets: the learning block's r̂ per step)
    return LATENCY_TARGET_COMPUTED_TORQUE if controller == "computed-torque" else LATENCY_TARGET


def control_latency(arms=("two_link", "ur5", "panda"), number=3000) -> list[dict]:
    """µs per step for every registered law: on its default backend (the compiled kernel
    where it has one), beside its floor and its Python body."""
    rows = []
    for arm in arms:
        robot = load_robot(arm)
        task = TaskSpace(robot)
        q = robot.home + 0.05
        v = np.full(robot.nv, 0.1)
        ref = Reference(robot.home, np.zeros(robot.nv), np.zeros(robot.nv),
                        task.x(robot.home), np.zeros(task.m), np.zeros(task.m))
        for name in LAWS:
            opts = ident.single_state_options(name)
            controller = make_controller(name, robot, task, **opts)
            python = make_controller(name, robot, task, backend="python", **opts)
            for c in (controller, python):
                c.reset(1e-3)
            floor = _floor_calls(name, robot, task, q, v, ref) or mpc_floor(controller, q, v, ref)
            calls = [lambda f=controller.step, q=q, v=v, ref=ref: f(0.0, q, v, ref),
                     lambda f=python.step, q=q, v=v, ref=ref: f(0.0, q, v, ref)]
            if floor is not None:  # (batches interleaved in the order ours, floor, Python)
                calls.insert(1, floor)
            times = best_times(calls, number)
            ours, py = times[0], times[-1]
            floor_us = times[1] if floor is not None else float("nan")
            row = {"arm": arm, "nv": robot.nv, "controller": name,
                   "backend": controller.backend, "floor_us": floor_us, "ours_us": ours,
                   "python_us": py, "ratio": ours / floor_us, "target": latency_target(name)}
            rows.append(row | ident.matrix_gamma_row(name, robot, task, q, v, ref, number))
    return rows


def _hand_loop_e6(robot, t, q0, ref, kp, kd):
    """The floor for E6: rnea + aba and the report's update, fixed gains, no abstraction."""
    m = robot.model
    d1, d2 = m.createData(), m.createData()
    q, v = q0.copy(), np.zeros(m.nv)
    dt = t[1] - t[0]
    Q = np.empty((len(t), m.nq))
    qr, vr, ar = ref.q, ref.v, ref.a
    for k in range(len(t)):
        tau = pin.rnea(m, d1, q, v, ar[k] + kd * (vr[k] - v) + kp * (qr[k] - q))
        Q[k] = q
        a = pin.aba(m, d2, q, v, tau)
        q, v = q + (v * dt + (0.5 * dt * dt) * a), v + a * dt
    return Q


def _hand_loop_osc(robot, task, t, q0, ref, kp, kd, kp_n, kd_n):
    """The floor for task-space control: OSC with posture, RK4 on ABA, written out by hand."""
    m = robot.model
    d, dp = m.createData(), m.createData()
    q, v = q0.copy(), np.zeros(m.nv)
    dt, h = t[1] - t[0], 0.5 * (t[1] - t[0])
    fid, S, zero, home = task.frame_id, task.S, np.zeros(m.nv), robot.home
    eye = np.eye(m.nv)
    Q = np.empty((len(t), m.nq))
    for k in range(len(t)):
        pin.forwardKinematics(m, d, q, v, zero)
        J = S @ pin.computeFrameJacobian(m, d, q, fid, LWA)[:3]
        x = S @ pin.updateFramePlacement(m, d, fid).translation
        dJv = S @ pin.getFrameClassicalAcceleration(m, d, fid, LWA).linear
        M = pin.crba(m, d, q)
        M = np.triu(M) + np.triu(M, 1).T
        n = pin.nonLinearEffects(m, d, q, v)
        MiJt = np.linalg.solve(M, J.T)
        L = np.linalg.inv(J @ MiJt)
        JbT = (MiJt @ L).T
        ax = ref.ddx[k] + kd * (ref.dx[k] - J @ v) + kp * (ref.x[k] - x) - dJv
        tau0 = M @ (kp_n * (home - q) - kd_n * v)
        tau = J.T @ (L @ ax + JbT @ n) + (eye - J.T @ JbT) @ tau0
        Q[k] = q
        a1 = pin.aba(m, dp, q, v, tau)
        v2 = v + h * a1
        a2 = pin.aba(m, dp, q + h * v, v2, tau)
        v3 = v + h * a2
        a3 = pin.aba(m, dp, q + h * v2, v3, tau)
        v4 = v + dt * a3
        a4 = pin.aba(m, dp, q + dt * v3, v4, tau)
        q = q + (dt / 6) * (v + 2 * v2 + 2 * v3 + v4)
        v = v + (dt / 6) * (a1 + 2 * a2 + 2 * a3 + a4)
    return Q


def closed_loop(duration_e6=10.0, duration_panda=2.0) -> list[dict]:
    rows = []
    setup = build(preset("report-e6").replace(dt=1e-3, duration=duration_e6))
    n = len(setup.t)

    def ours_e6():
        simulate(setup.controller, setup.plant, setup.reference, setup.t, setup.q0,
                 integrator="report")

    floor = run_time(lambda: _hand_loop_e6(setup.robot, setup.t, setup.q0, setup.reference,
                                            4.0, 4.0))
    ours = run_time(ours_e6)
    rows.append({"loop": "E6 computed torque, 2-DOF, dt = 1 ms", "steps": n,
                 "floor_us": floor / n * 1e6, "ours_us": ours / n * 1e6, "ratio": ours / floor,
                 "real_time_factor": duration_e6 / ours})
    setup = build(Scenario(robot="panda", space="task", dt=1e-3, duration=duration_panda,
                           torque_limit="none"))
    n = len(setup.t)
    c = setup.controller
    floor = run_time(lambda: _hand_loop_osc(
        setup.robot, setup.task, setup.t, setup.q0, setup.reference, c.kp[0, 0], c.kd[0, 0],
        c.posture.kp[0, 0], c.posture.kd[0, 0]))
    ours = run_time(lambda: simulate(c, setup.plant, setup.reference, setup.t, setup.q0,
                                      integrator="rk4", task=setup.task))
    rows.append({"loop": "Panda operational space, 7-DOF, RK4, dt = 1 ms", "steps": n,
                 "floor_us": floor / n * 1e6, "ours_us": ours / n * 1e6, "ratio": ours / floor,
                 "real_time_factor": duration_panda / ours})
    return rows


def growth_nv(arms=("two_link", "ur5", "panda"), duration=1.0) -> list[dict]:
    rows = []
    for arm in arms:
        setup = build(Scenario(robot=arm, space="joint", dt=1e-3, duration=duration,
                               integrator="report", torque_limit="none"))
        n = len(setup.t)
        ours = run_time(lambda s=setup: simulate(s.controller, s.plant, s.reference, s.t,
                                                  s.q0, integrator="report"))
        kp, kd = setup.controller.kp[0, 0], setup.controller.kd[0, 0]
        floor = run_time(
            lambda s=setup, kp=kp, kd=kd: _hand_loop_e6(s.robot, s.t, s.q0, s.reference, kp, kd)
        )
        rows.append({"arm": arm, "nv": setup.robot.nv, "floor_us": floor / n * 1e6,
                     "ours_us": ours / n * 1e6, "ratio": ours / floor})
    return rows


WHOLE_TARGETS = {  # the main job's whole process on a 2-core machine: seconds, and × the floor
    "main job": (1.0, 5.0),
    "main job --no-plot --quiet": (0.6, 3.0),
}


def whole_process(repeats: int = 5) -> list[dict]:
    """The main job as a user runs it, whole process (Python's start, imports, files, plots):
    median of ``repeats`` runs of each command, interleaved, beside ``import pinocchio``."""
    import shutil
    import statistics
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "track.py"
    if not script.is_file():
        return []  # an installed package without its checkout's scripts
    folder = Path(tempfile.mkdtemp(prefix="stack-bench-"))
    commands = {
        "main job": [str(script), "--space", "task", "--out", str(folder / "a")],
        "main job --no-plot --quiet": [str(script), "--space", "task", "--no-plot", "--quiet",
                                       "--out", str(folder / "b")],
        "floor: python -c 'import pinocchio'": ["-c", "import pinocchio"],
    }
    times: dict[str, list[float]] = {name: [] for name in commands}
    # Python's default: bytecode cached after a first run (a PYTHONDONTWRITEBYTECODE=1 in the
    # environment would compile every module of the checkout at every start, ~0.1 s more)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    try:
        for args in commands.values():  # the warm-up run: writes the bytecode caches
            subprocess.run([sys.executable, *args], check=True, capture_output=True, env=env)
        for _ in range(repeats):
            for name, args in commands.items():
                for out in ("a", "b"):
                    shutil.rmtree(folder / out, ignore_errors=True)
                start = time.perf_counter()
                subprocess.run([sys.executable, *args], check=True, capture_output=True,
                               env=env)
                times[name].append(time.perf_counter() - start)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    floor = statistics.median(times["floor: python -c 'import pinocchio'"])
    rows = []
    for name, values in times.items():
        median = statistics.median(values)
        target, ratio_target = WHOLE_TARGETS.get(name, (None, None))
        rows.append({"command": name, "median_s": median, "min_s": min(values),
                     "max_s": max(values), "ratio": median / floor, "target_s": target,
                     "ratio_target": ratio_target})
    return rows


def machine() -> dict:
    return {"python": platform.python_version(), "pinocchio": pin.__version__,
            "numpy": np.__version__, "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count()}


def blocks(quick: bool = False) -> dict:
    """Each block of figures by name, as a function that measures it."""
    return {
        "control_latency": lambda: control_latency(number=1000 if quick else 3000),
        "closed_loop": lambda: closed_loop(*(2.0, 0.5) if quick else (10.0, 2.0)),
        "memory": memory_growth,
        "batched": lambda: batched(batches=(1, 16, 256) if quick else (1, 16, 64, 256, 1024),
                                   duration=0.5 if quick else 2.0),
        "growth_nv": lambda: growth_nv(duration=0.5 if quick else 1.0),
        "whole_process": lambda: whole_process(repeats=3 if quick else 5),
        "qp_latency": lambda: qp_latency(number=300 if quick else 1000),
        "qp_along": lambda: qp_along_runs(duration=2.0 if quick else None),
        "qp_presets": lambda: preset_runs(repeats=1 if quick else 3),
        "qp_vs_pink": lambda: resolved_rate_vs_pink(number=100 if quick else 300),
        "toppra": lambda: toppra_time(repeats=1 if quick else 3),
        "retarget": lambda: retarget_time(number=300 if quick else 2000),
        "identification": lambda: ident.identification_time(repeats=1 if quick else 3),
        "adaptive_along": lambda: ident.adaptive_along(duration=5.0 if quick else None),
        "interactive": lambda: interactive_figures(duration=10.0 if quick else 30.0,
                                                   moves=4 if quick else 12),
        "mpc": lambda: mpc_figures(number=50 if quick else 200,
                                   loop_duration=0.3 if quick else 1.0),
        "collision": lambda: collision_figures(number=100 if quick else 500),
        "learning": lambda: learning_figures(number=300 if quick else 2000),
    }


def run_all(quick: bool = False, only: list[str] | None = None) -> dict:
    """Every block (or those named in ``only``), with the machine's description."""
    chosen = blocks(quick)
    if only:
        chosen = {name: chosen[name] for name in only}
    return {"machine": machine(), **{name: measure() for name, measure in chosen.items()}}


def format_tables(results: dict) -> str:
    """The figures as text tables, for the blocks present in ``results``."""
    lines = [f"machine: {json.dumps(results['machine'])}"]
    if "control_latency" in results:
        lines += _format_latency(results["control_latency"])
    if "closed_loop" in results:
        lines += ["", "closed loop [µs per simulated step]"]
        for r in results["closed_loop"]:
            lines.append(f"{r['loop']:48s} floor {r['floor_us']:8.2f} ours {r['ours_us']:8.2f} "
                         f"ratio {r['ratio']:5.2f} real-time factor "
                         f"{r['real_time_factor']:.0f}×")
    if "memory" in results:
        lines += ["", "memory (E6, dt = 1 ms): peak beyond the preallocated log"]
        for k, r in results["memory"].items():
            lines.append(f"{k:6s} steps {r['steps']:6d} log {r['log_bytes'] / 1e6:7.2f} MB "
                         f"other {r['other_bytes'] / 1e6:7.3f} MB")
    if "batched" in results:
        lines += ["", "batched computed torque, 2-DOF (E6)",
                  f"{'B':>5s} {'threads':>7s} {'µs/step':>9s} {'rollout-steps/s':>16s} "
                  f"{'× single':>9s}"]
        for r in results["batched"]:
            lines.append(f"{r['B']:5d} {r['threads']:7d} {r['us_per_step']:9.1f} "
                         f"{r['rollout_steps_per_s']:16.3g} {r['speedup_vs_single']:9.1f}")
    if results.get("whole_process"):
        lines += _format_whole(results["whole_process"])
    if "growth_nv" in results:
        lines += ["", "growth with nv: joint computed torque closed loop [µs per step]"]
        for r in results["growth_nv"]:
            lines.append(f"{r['arm']:9s} nv {r['nv']}  floor {r['floor_us']:7.2f} ours "
                         f"{r['ours_us']:7.2f} ratio {r['ratio']:5.2f}")
    if results.get("qp_latency"):
        lines += format_qp(results["qp_latency"], results.get("qp_presets", []))
    if results.get("qp_along"):
        lines += format_along(results["qp_along"])
    if "qp_vs_pink" in results:
        lines += format_pink(results["qp_vs_pink"])
    if "toppra" in results or "retarget" in results:
        lines += format_traj(results.get("toppra", {}), results.get("retarget", {}))
    if "identification" in results:
        lines += ident.format_ident(results["identification"])
    if results.get("adaptive_along"):
        lines += ident.format_adaptive_along(results["adaptive_along"])
    if "interactive" in results:
        lines += format_live(results["interactive"])
    if "mpc" in results:
        lines += format_mpc(results["mpc"])
    if "collision" in results:
        lines += format_collision(results["collision"])
    if "learning" in results:
        lines += format_learning(results["learning"])
    return "\n".join(lines)


def _format_latency(latency: list[dict]) -> list[str]:
    missed = [r for r in latency if r["ratio"] > r["target"]]  # (NaN: no floor, never missed)
    lines = ["", "control latency [µs per step]: ours (compiled kernel where marked *), its "
             "floor (the bare Pinocchio calls), the Python body",
             f"{'arm':9s} {'controller':18s} {'floor':>8s} {'ours':>8s} {'ratio':>6s} "
             f"{'target':>6s} {'python':>8s}"]
    for r in latency:
        lines.append(f"{r['arm']:9s} {r['controller']:18s} {r['floor_us']:8.2f} "
                     f"{r['ours_us']:8.2f}{'*' if r['backend'] == 'compiled' else ' '}"
                     f"{r['ratio']:6.2f} "
                     f"{r['target']:6.1f} {r['python_us']:8.2f}")
    lines.append(f"worst ratio {np.nanmax([r['ratio'] for r in latency]):.2f}; "
                 + ("every row within its target" if not missed else
                    "over target: " + ", ".join(f"{r['arm']}/{r['controller']}" for r in missed)))
    lines += ident.format_adaptive(latency)
    return lines


def _format_whole(whole: list[dict]) -> list[str]:
    lines = ["", "whole process [s]: median of runs interleaved (min-max), × the floor; "
             "bytecode cached (Python's default)",
             f"{'command':38s} {'median':>7s} {'min-max':>13s} {'ratio':>6s} "
             f"{'target':>13s}"]
    for r in whole:
        target = (f"≤{r['target_s']:g} s, ≤{r['ratio_target']:g}×"
                  if r["target_s"] is not None else "")
        lines.append(f"{r['command']:38s} {r['median_s']:7.2f} "
                     f"{r['min_s']:6.2f}-{r['max_s']:<6.2f} {r['ratio']:6.2f} {target:>13s}")
    missed = [r["command"] for r in whole if r["target_s"] is not None
              and (r["median_s"] > r["target_s"] or r["ratio"] > r["ratio_target"])]
    lines.append("every command within its targets" if not missed
                 else "over target: " + ", ".join(missed))
    return lines
