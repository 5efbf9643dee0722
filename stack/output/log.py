"""Run logs: preallocated arrays, metrics, and the CSV / NPZ / summary.json files.

File contract (other scripts read these names; keep them stable)
------------------------------------------------------------------
``log.csv``: header row, then one row per control step k: ``t``, ``q1..qn``, ``v1..vn``,
``tau1..taun`` (applied), ``tau_cmd1..tau_cmdn``, ``q_ref1..q_refn`` and, where a task space
is used, ``x1..xm``, ``x_ref1..x_refm``: 1-based, SI units, full double precision (17
significant digits). For kinematic runs the tau columns are absent and ``v`` holds the
commanded joint velocity. An interactive run (``--interactive``) adds ``target1..m`` (the
page's target: task [m] or joint [rad]), each gain's diagonal (``kp1..``, ``kd1..``, ...) and
``f_ext1..3`` (the push at the end effector, world frame [N]). A run that checks collisions
(:mod:`stack.collision`) adds ``d_min`` [m] (the smallest signed distance over its pairs),
``d_min_pair`` (that pair's index in ``settings.collision``'s order) and ``d_witness1..6`` (its
witness points on the two geometries, world frame [m]), in log.npz as ``d_min``,
``d_min_pair``, ``d_witness``; summary.json's ``metrics.collision`` is
:mod:`stack.collision.report`'s.

``summary.json``: ``metrics`` → ``joint`` (and ``task`` where a task space is used), each with
``rms``, ``max``, ``final``, ``steady_state`` (norms of the error vector [rad] or [m]), and
``metrics.settling_time`` [s], ``metrics.effort`` [N²·m²·s], ``metrics.saturated_time`` [s],
``metrics.diverged``, ``metrics.limits`` (``position``, ``velocity``, ``torque`` → ``time_beyond``
[s] and ``max_excess`` [rad, rad/s, N·m]: the plant's state and the commanded torque against
the run's :class:`~stack.model.limits.JointLimits`; where a limit was left, ``worst``: the ``joint``
that went farthest beyond it, the ``time`` [s] it first left it, its ``max_excess`` and
``time_beyond``, and ``joints``: every joint that left it); ``solver`` (a QP law's record, or
null);
``adaptation`` (the adaptive law's final estimate, with its error where the plant is known);
``settings``; ``divergence`` (time and cause, or null); ``interrupted``
(true for a run stopped by SIGINT or SIGTERM, whose log holds the steps done) and
``interruption`` (``time`` reached, ``duration`` asked [s], ``signal``; or null); ``steps``;
``version``; an interactive run adds ``interactive`` (the pacing's figures and the page's
events, :mod:`stack.live`).

A log thinned to every N-th step (``log_every``) keeps the last step too, and its metrics are
those of every step (``full_metrics``, computed by the runner as it streams).

Metric definitions
------------------
error e_k = reference − actual; |·| the Euclidean norm at each step.
rms = sqrt(mean |e_k|²); max = max |e_k|; final = |e_N|; steady_state = mean |e_k| over the
last 10 % of the run (``STEADY_FRACTION``); settling_time = the first time after which |e|
stays within 2 % of its maximum (``SETTLING_BAND``) in the tracked space (task if used, else
joint), NaN if it never does; effort = Σ τ_kᵀτ_k dt over the applied (held) torques, i.e. every
row but a complete run's last, whose command is computed at t_N and never applied;
saturated_time = dt × number of those steps whose commanded torque exceeded a limit.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stack.errors import SimulationDiverged
from stack.model.limits import limit_excess
from stack.output.atomic import atomic_path, write_text
from stack.output.run_files import LOG_FILES

STEADY_FRACTION = 0.1
SETTLING_BAND = 0.02


@dataclass
class RunLog:
    """Arrays of a run (rows = control steps); ``n_rows`` rows are filled."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_ref: np.ndarray
    tau: np.ndarray | None = None
    tau_cmd: np.ndarray | None = None
    x: np.ndarray | None = None
    x_ref: np.ndarray | None = None
    dt: float = 0.0
    torque_limit: np.ndarray | None = None
    settings: dict = field(default_factory=dict)
    task_error: object = None  # (x_ref, x) → error, for a pose; None: x_ref − x
    divergence: dict | None = None
    wall_time: float = float("nan")
    full_metrics: dict | None = None  # a thinned log's: the metrics of every step
    limits: object = None  # the JointLimits the run is measured against (metrics["limits"])
    joint_names: list | None = None  # one per velocity: metrics["limits"] names the joints
    diagnostics: dict | None = None  # a law's per-step record (a QP's), one entry per step
    diagnostics_summary: dict | None = None
    diagnostics_name: str = "solver"  # summary.json's key for it: "solver", "adaptation"
    interrupted: dict | None = None  # {"time", "duration"} [s] of a run stopped by a signal
    extra: dict | None = None  # more columns, name → (K,) or (K, n): an interactive run's
    extra_summary: dict | None = None  # more summary.json keys (an interactive run's record)
    collision: dict | None = None  # metrics["collision"] (stack.collision.report), or None

    @classmethod
    def allocate(cls, t, nq, nv, q_ref, *, torque: bool, x_ref=None, **kw) -> RunLog:
        n = len(t)
        return cls(
            t=t,
            q=np.full((n, nq), np.nan),
            v=np.full((n, nv), np.nan),
            q_ref=q_ref,
            tau=np.full((n, nv), np.nan) if torque else None,
            tau_cmd=np.full((n, nv), np.nan) if torque else None,
            x=np.full((n, x_ref.shape[1]), np.nan) if x_ref is not None else None,
            x_ref=x_ref,
            **kw,
        )

    def truncate(self, n_rows: int) -> None:
        """Keep the first ``n_rows`` rows (after a divergence)."""
        for name in ("t", "q", "v", "q_ref", "tau", "tau_cmd", "x", "x_ref"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, value[:n_rows])

    @property
    def diverged(self) -> bool:
        return self.divergence is not None

    def divergence_error(self) -> SimulationDiverged | None:
        """The divergence as the package's error (time and cause), or None."""
        if self.divergence is None:
            return None
        return SimulationDiverged(self.divergence["time"], self.divergence["cause"])

    @property
    def kinematic(self) -> bool:
        return self.tau is None

    def task_errors(self) -> np.ndarray:
        """Task error rows x_ref ⊖ x (orientations on SO(3) for a pose task)."""
        if self.task_error is None:
            return self.x_ref - self.x
        return np.array([self.task_error(a, b) for a, b in zip(self.x_ref, self.x)])

    # ------------------------------------------------------------------ metrics
    def metrics(self) -> dict:
        if self.full_metrics is not None:
            return self.full_metrics
        joint = np.linalg.norm(self.q_ref - self.q, axis=1)
        tracked = None if self.x is None else np.linalg.norm(self.task_errors(), axis=1)
        effort, saturated = 0.0, 0.0
        tau_held = None
        if self.tau is not None and len(self.t):
            # the torques held over a step: every row but a complete run's last (computed at
            # t_N, never applied), and never a non-finite command
            held = slice(None) if self.diverged else slice(0, len(self.t) - 1)
            tau, tau_cmd = self.tau[held], self.tau_cmd[held]
            tau_held = tau_cmd
            finite = np.all(np.isfinite(tau), axis=1)
            effort = float(np.sum(tau[finite] ** 2) * self.dt)
            if self.torque_limit is not None:
                over = np.any(np.abs(tau_cmd) > self.torque_limit, axis=1)
                saturated = float(np.count_nonzero(over) * self.dt)
        out = run_metrics(self.t, joint, tracked, effort, saturated, self.diverged,
                          kinematic=self.tau is None,
                          limits=limit_excess(self.limits, self.dt, self.q, self.v, tau_held,
                                              self.joint_names))
        if self.collision is not None:
            out["collision"] = self.collision
        return out

    # ------------------------------------------------------------------ files
    def columns(self) -> tuple[list[str], np.ndarray]:
        nq, nv = self.q.shape[1], self.v.shape[1]
        names = ["t"] + [f"q{i}" for i in range(1, nq + 1)] + [f"v{i}" for i in range(1, nv + 1)]
        blocks = [self.t[:, None], self.q, self.v]
        if self.tau is not None:
            names += [f"tau{i}" for i in range(1, nv + 1)]
            names += [f"tau_cmd{i}" for i in range(1, nv + 1)]
            blocks += [self.tau, self.tau_cmd]
        names += [f"q_ref{i}" for i in range(1, nq + 1)]
        blocks.append(self.q_ref)
        if self.x is not None:
            m = self.x.shape[1]
            names += [f"x{i}" for i in range(1, m + 1)] + [f"x_ref{i}" for i in range(1, m + 1)]
            blocks += [self.x, self.x_ref]
        for name, values in (self.extra or {}).items():
            one = np.ndim(values) == 1  # one value per step: the column is the name itself
            values = np.asarray(values, dtype=float).reshape(len(self.t), -1)
            names += [name] if one else [f"{name}{i}" for i in range(1, values.shape[1] + 1)]
            blocks.append(values)
        return names, np.hstack(blocks)

    def save_csv(self, path: str | Path) -> None:
        names, table = self.columns()
        with atomic_path(path) as tmp:
            np.savetxt(tmp, table, delimiter=",", header=",".join(names), comments="",
                       fmt="%.17g")

    def save_npz(self, path: str | Path) -> None:
        arrays = {
            k: getattr(self, k) for k in ("t", "q", "v", "q_ref", "tau", "tau_cmd", "x", "x_ref")
        }
        arrays = {k: v for k, v in arrays.items() if v is not None}
        arrays.update(self.diagnostics or {})
        arrays.update(self.extra or {})
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, dt=self.dt, settings=json.dumps(self.settings), **arrays)

    def summary(self) -> dict:
        from stack import __version__

        return {
            "version": __version__,
            "metrics": self.metrics(),
            "settings": self.settings,
            "divergence": self.divergence,
            "interrupted": self.interrupted is not None,
            "interruption": self.interrupted,  # {"time" reached, "duration", "signal"} or null
            "steps": int(self.settings.get("steps", len(self.t))),
            "solver": None,
            self.diagnostics_name: self.diagnostics_summary,
            "wall_time": self.wall_time,
            **(self.extra_summary or {}),
        }

    def save(self, directory: str | Path) -> Path:
        """Write ``log.csv``, ``log.npz`` and ``summary.json`` into ``directory``, each whole
        or not at all (a temporary name, then renamed); summary.json last, so a folder with
        one holds a complete run."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        csv, npz, summary = (directory / name for name in LOG_FILES)
        self.save_csv(csv)
        self.save_npz(npz)
        write_text(summary, json.dumps(_jsonable(self.summary()), indent=2))
        return directory


def run_metrics(t, joint_norm, task_norm, effort: float, saturated_time: float,
                diverged: bool, *, kinematic: bool = False, limits: dict | None = None) -> dict:
    """summary.json's metrics from the error norms of every step (joint; task, or None), the
    effort [N²·m²·s] and the saturated time [s]: the one formulation, whether the log kept
    every row (RunLog.metrics) or every N-th (the runner's thinned path)."""
    out: dict = {"joint": norm_metrics(t, joint_norm)}
    tracked = joint_norm
    if task_norm is not None:
        out["task"] = norm_metrics(t, task_norm)
        tracked = task_norm
    out["settling_time"] = settling_time_of(t, tracked)
    out["effort"], out["saturated_time"] = (0.0, 0.0) if kinematic else (effort, saturated_time)
    out["diverged"] = bool(diverged)
    out["limits"] = limits or {}
    return out


def error_metrics(t: np.ndarray, error: np.ndarray) -> dict:
    return norm_metrics(t, np.linalg.norm(error, axis=1))


def norm_metrics(t: np.ndarray, norm: np.ndarray) -> dict:
    if len(norm) == 0:
        return {"rms": math.nan, "max": math.nan, "final": math.nan, "steady_state": math.nan}
    window = t >= t[0] + (1.0 - STEADY_FRACTION) * (t[-1] - t[0])
    return {
        "rms": float(np.sqrt(np.mean(norm**2))),
        "max": float(norm.max()),
        "final": float(norm[-1]),
        "steady_state": float(norm[window].mean()),
    }


def settling_time(t: np.ndarray, error: np.ndarray) -> float:
    return settling_time_of(t, np.linalg.norm(error, axis=1))


def settling_time_of(t: np.ndarray, norm: np.ndarray) -> float:
    if len(norm) == 0 or not np.all(np.isfinite(norm)):
        return math.nan
    band = SETTLING_BAND * norm.max()
    outside = np.nonzero(norm > band)[0]
    if len(outside) == 0:
        return float(t[0])
    last = outside[-1]
    return float(t[last + 1]) if last + 1 < len(t) else math.nan


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(obj) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def load_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a ``log.csv`` by name."""
    table = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.asarray(table[name]) for name in table.dtype.names}
