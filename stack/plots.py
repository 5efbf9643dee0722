"""PNG plots of a run, with matplotlib's non-interactive Agg backend (no window, no display).

Each figure is titled with the robot, the controller and its gains, and the headline metric.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stack.log import RunLog  # noqa: E402


def _title(log: RunLog, what: str) -> str:
    s = log.settings
    gains = ", ".join(
        f"{k}={v[0]:g}" if len(set(v)) == 1 else f"{k}={v}"
        for k, v in s.get("gains", {}).items()
        if isinstance(v, list) and v and not isinstance(v[0], list)
    )
    m = log.metrics()
    if "task" in m:
        headline = f"task RMS {m['task']['rms'] * 1e3:.3g} mm"
    else:
        headline = f"joint RMS {m['joint']['rms']:.3g} rad"
    return f"{what}: {s.get('robot', '?')}, {s.get('controller', '?')} ({gains}) · {headline}"


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_joints(log: RunLog, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i in range(log.q.shape[1]):
        (line,) = ax.plot(log.t, log.q[:, i], label=f"q{i + 1}")
        ax.plot(log.t, log.q_ref[:, i], "--", color=line.get_color(), label=f"q{i + 1} ref")
    ax.set(xlabel="t [s]", ylabel="joint angle [rad]", title=_title(log, "joints"))
    ax.legend(ncol=2, fontsize=8)
    ax.grid(True)
    return _save(fig, path)


def plot_joint_errors(log: RunLog, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    e = log.q_ref - log.q
    for i in range(e.shape[1]):
        ax.plot(log.t, e[:, i], label=f"e{i + 1} = q{i + 1},ref − q{i + 1}")
    ax.set(xlabel="t [s]", ylabel="joint error [rad]", title=_title(log, "joint errors"))
    ax.legend(fontsize=8)
    ax.grid(True)
    return _save(fig, path)


def plot_torques(log: RunLog, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i in range(log.tau.shape[1]):
        (line,) = ax.plot(log.t, log.tau[:, i], label=f"τ{i + 1} applied")
        if not np.allclose(log.tau_cmd[:, i], log.tau[:, i]):
            ax.plot(log.t, log.tau_cmd[:, i], ":", color=line.get_color(), label=f"τ{i + 1} cmd")
        if log.torque_limit is not None and np.isfinite(log.torque_limit[i]):
            for sign in (1, -1):
                ax.axhline(sign * log.torque_limit[i], color=line.get_color(), lw=0.8, ls="--")
    ax.set(xlabel="t [s]", ylabel="torque [N·m]", title=_title(log, "torques (dashed: limits)"))
    ax.legend(fontsize=8)
    ax.grid(True)
    return _save(fig, path)


def plane_coordinates(x_ref: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
    """2-D coordinates of task paths: as they are for m = 2, else in the reference's best plane."""
    if x_ref.shape[1] == 2:
        return x_ref, x, ["X [m]", "Y [m]"]
    centre = x_ref.mean(axis=0)
    _, _, Vt = np.linalg.svd(x_ref - centre)
    basis = Vt[:2]
    return (x_ref - centre) @ basis.T, (x - centre) @ basis.T, ["u [m]", "w [m]"]


def plot_task_path(log: RunLog, path: Path) -> Path:
    ref, actual, labels = plane_coordinates(log.x_ref, log.x)
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(ref[:, 0], ref[:, 1], "k--", label="reference")
    ax.plot(actual[:, 0], actual[:, 1], label="end effector")
    ax.plot(actual[0, 0], actual[0, 1], "o", label="start")
    ax.set(xlabel=labels[0], ylabel=labels[1], title=_title(log, "path"))
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax.grid(True)
    return _save(fig, path)


def plot_task_errors(log: RunLog, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    e = log.task_errors()
    for i in range(e.shape[1]):
        ax.plot(log.t, e[:, i], label=f"e{i + 1} = x{i + 1},ref − x{i + 1}")
    ax.plot(log.t, np.linalg.norm(e, axis=1), "k", lw=1, label="|e|")
    ax.set(xlabel="t [s]", ylabel="task error [m]", title=_title(log, "task errors"))
    ax.legend(fontsize=8)
    ax.grid(True)
    return _save(fig, path)


def plot_run(log: RunLog, directory: str | Path) -> list[Path]:
    """Every plot that applies to ``log``, as PNG files in ``directory``."""
    directory = Path(directory)
    paths = [
        plot_joints(log, directory / "joints.png"),
        plot_joint_errors(log, directory / "joint_errors.png"),
    ]
    if log.tau is not None:
        paths.append(plot_torques(log, directory / "torques.png"))
    if log.x is not None:
        paths += [
            plot_task_path(log, directory / "task_path.png"),
            plot_task_errors(log, directory / "task_errors.png"),
        ]
    return paths
