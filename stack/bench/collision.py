"""The collision distances' benchmark figures (``scripts/bench.py --only collision``): µs per
step of the distances on the Panda (its 44 self-collision pairs alone, and with three
obstacles: a sphere, a box and a capsule), hulls against meshes, per pair and for all pairs;
the exact d_min through the broad phase (:meth:`Collision.closest`, what the plant records);
the 2-link arm's; the rows a law would read (d, n, J_d within 0.1 m, broad phase), compiled
where the kernels are built and in Python; and each QP law's step on obstacle-panda-circle with
its collision rows beside its free step (no obstacle), compiled and in Python."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

OBSTACLES = ("sphere:0.4,0,0.5,0.05", "box:0.3,0.2,0.3,0.1,0.2,0.05,0.3,0.2,0.1",
             "capsule:0.3,-0.2,0.5,0.03,0.2,1.0,0,0")
INFLUENCE = 0.1  # [m]: the rows' influence distance


def _best_us(f, number: int, repeats: int = 5) -> float:
    """The best of ``repeats`` means of ``number`` calls [µs] (the least disturbed)."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(number):
            f()
        best = min(best, (time.perf_counter() - start) / number)
    return best * 1e6


def collision_figures(number: int = 500) -> list[dict]:
    """One row per case: µs of ``pin.computeDistances`` over all pairs (the floor), of every
    pair's distance as :meth:`Collision.distances` reads them, of the exact d_min through the
    broad phase (``Collision.closest``: the pairs computed in order of their bounds) and of the
    rows within :data:`INFLUENCE` (broad phase); per pair; at a spread of configurations about
    home; and how many pairs the broad phase computed exactly."""
    from stack.collision.distance import Collision
    from stack.collision.obstacles import obstacles_of
    from stack.model.robot import load_robot

    rows = []
    rng = np.random.default_rng(0)
    cases = (("panda", (), True), ("panda", OBSTACLES, True), ("panda", (), False),
             ("panda", OBSTACLES, False), ("two_link", OBSTACLES[:1], True))
    robots: dict = {}
    for arm, obstacles, hulls in cases:
        robot = robots.setdefault(arm, load_robot(arm))
        c = Collision(robot, obstacles_of(obstacles), hulls=hulls)
        Q = [robot.home + rng.normal(0, 0.2, robot.nv) for _ in range(16)]
        n = number if hulls else max(5, number // 100)
        at = iter(range(10**9))

        def floor(c=c, Q=Q, at=at):
            pin.computeDistances(c.model, c.data, c.geom, c.gdata, Q[next(at) % 16])

        def ours(c=c, Q=Q, at=at):
            c.distances(Q[next(at) % 16])

        def closest(c=c, Q=Q, at=at):
            c.closest(Q[next(at) % 16])

        def near(c=c, Q=Q, at=at):
            c.rows(Q[next(at) % 16], INFLUENCE)

        in_python = c.copy()
        in_python.kernel = None  # its Python body

        def near_in_python(c=in_python, Q=Q, at=at):
            c.rows(Q[next(at) % 16], INFLUENCE)

        floor_us, ours_us = _best_us(floor, n), _best_us(ours, n)
        exact = [_exact_pairs(c, q) for q in Q]
        rows.append({"kind": "distances", "arm": arm, "obstacles": len(obstacles), "geometry":
                     "hulls" if hulls else "meshes", "pairs": c.n_pairs,
                     "floor_us": floor_us, "ours_us": ours_us,
                     "per_pair_us": ours_us / c.n_pairs,
                     "d_min_us": _best_us(closest, n),
                     "d_min_exact": float(np.mean([e[0] for e in exact])),
                     "rows_us": _best_us(near, n) if hulls else float("nan"),
                     "rows_compiled": c.kernel is not None,
                     "rows_python_us": _best_us(near_in_python, n) if hulls else float("nan"),
                     "rows_exact": float(np.mean([e[1] for e in exact])),
                     "rows": float(np.mean([len(c.rows(q, INFLUENCE).d) for q in Q]))})
    return rows + avoidance_figures()


def _exact_pairs(c, q) -> tuple[int, int]:
    """How many pairs the broad phase leaves to coal at q: for d_min (bound ≤ d_min) and for
    the rows (bound < :data:`INFLUENCE`)."""
    d_min = c.closest(q)[0]
    bound = c.bounds.lower_bounds(c._placements)  # at q, placed by closest
    return int(np.count_nonzero(bound <= d_min)), int(np.count_nonzero(bound < INFLUENCE))


AVOIDING_LAWS = ("qp-inverse-dynamics", "qp-computed-torque", "qp-resolved-rate")


def avoidance_figures(preset_name: str = "obstacle-panda-circle", duration: float | None = None
                      ) -> list[dict]:
    """Per QP law, the preset's closed-loop run with its obstacle (collision rows) and without
    (free), each on the backend "auto" (the law's kernel where it has one, the collision rows
    in it; qp-resolved-rate, which has none, its Python body with the rows compiled) and on
    "python" (every part on its Python body): µs per step of the law's ``step`` (mean over the
    run, its median, and the mean over the steps that had rows), the steps with rows, the
    run's d_min [m] and task RMS [m], and the mean µs of its QP solves per step (ProxQP's, and
    with rows the active-set method's: the law's own record, ``qp_solve_us``)."""
    from stack.presets import preset
    from stack.scenario import build, simulate_setup

    base = preset(preset_name)
    if duration is not None:
        base = base.replace(duration=duration)
    out = []
    for name in AVOIDING_LAWS:
        for obstacles, backend in ((base.obstacles, "auto"), ((), "auto"),
                                   (base.obstacles, "python"), ((), "python")):
            setup = build(base.replace(controller=name, obstacles=obstacles, backend=backend))
            law, spent = setup.controller, []
            body = law.step

            def timed(t, q, v, ref, body=body, spent=spent):
                start = time.perf_counter()
                command = body(t, q, v, ref)
                spent.append(time.perf_counter() - start)
                return command

            # the simulator takes the law's step once a run: this instance's, timed
            law.__class__ = type(type(law).__name__, (type(law),),
                                 {"step": property(lambda self, timed=timed: timed)})
            log = simulate_setup(setup)
            us = np.array(spent) * 1e6
            counts = law.row_counts() if obstacles else np.zeros(len(us), dtype=int)
            with_rows = counts[: len(us)] > 0
            d_min = (log.extra or {}).get("d_min")
            solve_us = law.diagnostics()["qp_solve_us"]
            parts = law.compiled_parts
            out.append({"kind": "law", "law": name, "rows_on": bool(obstacles),
                        "backend": law.backend + ("+rows" if parts else ""),
                        "steps": len(us), "steps_with_rows": int(np.count_nonzero(with_rows)),
                        "us": float(us.mean()), "median_us": float(np.median(us)),
                        "us_with_rows": float(us[with_rows].mean()) if with_rows.any()
                        else float("nan"),
                        "qp_us": float(solve_us.sum() / len(us)),
                        "d_min": float(np.min(d_min)) if d_min is not None else float("nan"),
                        "task_rms": float(log.metrics()["task"]["rms"])})
    return out


def format_collision(rows: list[dict]) -> list[str]:
    laws = [r for r in rows if r.get("kind") == "law"]
    rows = [r for r in rows if r.get("kind") != "law"]
    lines = ["", "collision distances [µs per step] (pin.computeDistances: the floor; all: the "
             "d of every pair; d_min: the exact minimum through the broad phase; rows: (d, n, "
             f"J_d) of the pairs within {INFLUENCE:g} m, broad phase, compiled where the "
             "kernels have them (rows py: the Python body); exact: the pairs coal computed "
             "for each)",
             f"{'arm':9s} {'obst':>4s} {'geometry':8s} {'pairs':>5s} {'floor':>8s} "
             f"{'all':>8s} {'per pair':>8s} {'d_min':>8s} {'exact':>5s} {'rows':>8s} "
             f"{'rows py':>8s} {'exact':>5s} {'near':>5s}"]
    for r in rows:
        lines.append(f"{r['arm']:9s} {r['obstacles']:4d} {r['geometry']:8s} {r['pairs']:5d} "
                     f"{r['floor_us']:8.1f} {r['ours_us']:8.1f} {r['per_pair_us']:8.2f} "
                     f"{r['d_min_us']:8.1f} {r['d_min_exact']:5.1f} {r['rows_us']:8.1f} "
                     f"{r['rows_python_us']:8.1f} {r['rows_exact']:5.1f} {r['rows']:5.1f}")
    if laws:
        lines += ["", "QP laws on obstacle-panda-circle [µs per step of the law's step]: with "
                  "the obstacle (rows) and without (free), on the backend auto (compiled: the "
                  "law's kernel, rows in it; python+rows: its Python body, the rows compiled) "
                  "and python; qp: the QP solves per step (ProxQP, or with rows the active-set "
                  "method); ratio: rows/free, same backend",
                  f"{'law':20s} {'backend':>12s} {'obst':>5s} {'steps':>6s} {'w/ rows':>7s} "
                  f"{'mean':>8s} {'median':>8s} {'on rows':>8s} {'qp':>7s} {'ratio':>6s} "
                  f"{'d_min mm':>9s} {'rms mm':>8s}"]
        for r in laws:
            free = [f for f in laws if f["law"] == r["law"] and not f["rows_on"]
                    and f["backend"].split("+")[0] == r["backend"].split("+")[0]]
            ratio = r["us"] / free[0]["us"] if r["rows_on"] and free else float("nan")
            lines.append(f"{r['law']:20s} {r['backend']:>12s} "
                         f"{'rows' if r['rows_on'] else 'free':>5s} "
                         f"{r['steps']:6d} {r['steps_with_rows']:7d} {r['us']:8.1f} "
                         f"{r['median_us']:8.1f} {r['us_with_rows']:8.1f} {r['qp_us']:7.1f} "
                         f"{ratio:6.2f} {r['d_min'] * 1e3:9.2f} {r['task_rms'] * 1e3:8.3f}")
    return lines
