"""PNG plots of a run, drawn with matplotlib's Agg canvas (no window, no display, no pyplot).

Each figure is titled, on two lines, with what it shows, the robot, the controller and its
gains, and the headline metric. A long run is drawn from its samples decimated to what a
figure can show (:func:`decimate`: each bucket of samples keeps every line's minimum and
maximum, so peaks and the envelope look as they would with every sample). Margins and title
heights are fixed (no layout search) and a legend goes in the corner with the fewest points
(no box search): a figure costs its drawing and nothing else.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from stack.output.atomic import atomic_path
from stack.output.log import RunLog
from stack.output.run_files import PLOT_FILES

JOINTS, JOINT_ERRORS, TORQUES, TASK_PATH, TASK_ERRORS = PLOT_FILES

MAX_POINTS = 4000  # per line: more than a 880-pixel-wide axis can show
DPI = 110
LIMIT_STYLE = {"color": "0.35", "lw": 0.9, "ls": (0, (6, 3))}  # limits: grey dashes
RC = {"axes.titley": 1.0}  # titles at a fixed height (no search)
TICKS = 5  # at most this many tick intervals an axis: each label costs a text layout


def decimate(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS):
    """(t, y), y (N,) or (N, k), reduced to at most about ``max_points`` rows: the samples are
    cut into buckets and each keeps, for every column, the rows of its minimum and maximum
    (in time order, first and last sample kept), so every line keeps its envelope and peaks."""
    n = len(t)
    if n <= max_points:
        return t, y
    columns = y.reshape(n, -1)
    k = columns.shape[1]
    buckets = max(1, max_points // (2 * k))
    size = -(-n // buckets)
    pad = buckets * size - n
    if pad:
        columns = np.concatenate((columns, np.repeat(columns[-1:], pad, axis=0)))
    blocks = columns.reshape(buckets, size, k)
    start = (np.arange(buckets) * size)[:, None]
    rows = np.concatenate(((blocks.argmin(axis=1) + start).ravel(),
                           (blocks.argmax(axis=1) + start).ravel(), [0, n - 1]))
    rows = np.unique(np.minimum(rows, n - 1))
    return t[rows], y[rows]


def _title(log: RunLog, what: str, metrics: dict) -> str:
    s = log.settings
    gains = ", ".join(
        f"{k}={v[0]:g}" if len(set(v)) == 1 else f"{k}={v}"
        for k, v in s.get("gains", {}).items()
        if isinstance(v, list) and v and not isinstance(v[0], list)
    )
    if "task" in metrics:
        headline = f"task RMS {metrics['task']['rms'] * 1e3:.3g} mm"
    else:
        headline = f"joint RMS {metrics['joint']['rms']:.3g} rad"
    law = f"{s.get('controller', '?')}" + (f" ({gains})" if gains else "")
    return f"{what} · {headline}\n{s.get('robot', '?')}, {law}"


def _figure(size=(8, 4.5)):
    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.12, top=0.86)
    ax = fig.add_subplot()
    ax.locator_params(nbins=TICKS)
    return fig, ax


CORNERS = {"upper right": (1, 1), "upper left": (0, 1), "lower left": (0, 0),
           "lower right": (1, 0)}


def _legend(ax, **kwargs) -> None:
    """The legend in the corner where the fewest plotted points are: matplotlib's "best"
    tests every candidate box against every line segment (a tenth of a second a figure)."""
    xlo, xhi = ax.get_xlim()
    ylo, yhi = ax.get_ylim()
    points = [line.get_xydata() for line in ax.get_lines() if len(line.get_xdata()) > 1]
    xy = np.concatenate(points) if points else np.zeros((0, 2))
    u = (xy[:, 0] - xlo) / (xhi - xlo or 1.0)
    w = (xy[:, 1] - ylo) / (yhi - ylo or 1.0)

    def crowd(corner):
        cx, cy = corner
        near_x = u > 0.6 if cx else u < 0.4
        near_y = w > 0.6 if cy else w < 0.4
        return int(np.count_nonzero(near_x & near_y))

    loc = min(CORNERS, key=lambda name: crowd(CORNERS[name]))  # ties: the first, upper right
    ax.legend(loc=loc, fontsize=8, **kwargs)


def _save(fig: Figure, path: Path) -> Path:
    """Draw and write the figure as an RGB PNG at zlib level 1 (a figure has no transparency:
    a quarter less to filter and compress than savefig's RGBA; files about 2× level 6's)."""
    canvas = fig.canvas
    canvas.draw()
    rgba = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw",
                            "RGBA", 0, 1)
    with atomic_path(path) as tmp:
        rgba.convert("RGB").save(tmp, "png", compress_level=1)
    return path


def _series(log: RunLog, *columns: np.ndarray):
    """The run's time and the given (N, k) arrays, decimated together."""
    widths = [c.shape[1] for c in columns]
    t, stacked = decimate(log.t, np.hstack(columns))
    return t, np.split(stacked, np.cumsum(widths)[:-1], axis=1)


NEAR_LIMIT = 0.1  # a position limit is drawn where the run comes within this share of it
BAND = {"color": "0.93", "zorder": 0, "lw": 0}  # the region beyond every torque limit


def _beyond_bands(ax, bounds) -> None:
    """Shade what lies beyond the outermost of ``bounds`` in view, above the largest
    positive-side and below the smallest (beyond every limit drawn, so no joint may be
    there), keeping the view. (Not on the joints plot: one joint's position limit is not
    another's.)"""
    bounds = np.asarray(bounds, dtype=float)
    if not bounds.size:
        return
    bottom, top = ax.get_ylim()
    centre = 0.5 * (bottom + top)
    above, below = bounds[bounds >= centre], bounds[bounds < centre]
    if above.size and above.max() < top:
        ax.axhspan(above.max(), top, **BAND)
    if below.size and below.min() > bottom:
        ax.axhspan(bottom, below.min(), **BAND)
    ax.set_ylim(bottom, top)


def limits_in_view(log: RunLog) -> list[tuple[int, float]]:
    """(joint index, limit [rad]) of the position limits a run's q or q_ref comes near
    (within NEAR_LIMIT of the joint's range), which the joints plot draws."""
    lim = getattr(log, "limits", None)
    if lim is None or log.q.shape[1] != len(lim.q_min) or not len(log.t):
        return []
    out = []
    for i in range(log.q.shape[1]):
        lo, hi = lim.q_min[i], lim.q_max[i]
        if not (np.isfinite(lo) and np.isfinite(hi)):
            continue
        near = NEAR_LIMIT * (hi - lo)
        values = np.concatenate([log.q[:, i], log.q_ref[:, i]])
        for bound, reached in ((lo, values.min() <= lo + near), (hi, values.max() >= hi - near)):
            if reached:
                out.append((i, float(bound)))
    return out


def plot_joints(log: RunLog, path: Path, metrics: dict) -> Path:
    fig, ax = _figure()
    t, (q, q_ref) = _series(log, log.q, log.q_ref)
    for i in range(q.shape[1]):
        (line,) = ax.plot(t, q[:, i], label=f"q{i + 1}")
        ax.plot(t, q_ref[:, i], "--", color=line.get_color(), label=f"q{i + 1} ref")
    for n, (_, bound) in enumerate(limits_in_view(log)):  # the limits the run comes near
        ax.axhline(bound, **LIMIT_STYLE, label="position limits" if n == 0 else None)
    ax.set(xlabel="t [s]", ylabel="joint angle [rad]", title=_title(log, "joints", metrics))
    _legend(ax, ncol=2)
    ax.grid(True)
    return _save(fig, path)


def plot_joint_errors(log: RunLog, path: Path, metrics: dict) -> Path:
    fig, ax = _figure()
    t, (e,) = _series(log, log.q_ref - log.q)
    for i in range(e.shape[1]):
        ax.plot(t, e[:, i], label=f"e{i + 1} = q{i + 1},ref − q{i + 1}")
    ax.set(xlabel="t [s]", ylabel="joint error [rad]", title=_title(log, "joint errors", metrics))
    _legend(ax)
    ax.grid(True)
    return _save(fig, path)


def plot_torques(log: RunLog, path: Path, metrics: dict) -> Path:
    fig, ax = _figure()
    t, (tau, tau_cmd) = _series(log, log.tau, log.tau_cmd)
    limited = False
    for i in range(tau.shape[1]):
        (line,) = ax.plot(t, tau[:, i], label=f"τ{i + 1} applied")
        if not np.allclose(log.tau_cmd[:, i], log.tau[:, i]):
            ax.plot(t, tau_cmd[:, i], ":", color=line.get_color(), label=f"τ{i + 1} commanded")
        if log.torque_limit is not None and np.isfinite(log.torque_limit[i]):
            for sign in (1, -1):
                ax.axhline(sign * log.torque_limit[i], **LIMIT_STYLE,
                           label=None if limited else "± limits")
                limited = True
    if log.torque_limit is not None:
        finite = log.torque_limit[np.isfinite(log.torque_limit)]
        _beyond_bands(ax, np.concatenate([finite, -finite]))
    ax.set(xlabel="t [s]", ylabel="torque [N·m]", title=_title(log, "torques", metrics))
    _legend(ax)
    ax.grid(True)
    return _save(fig, path)


def plane_coordinates(x_ref: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
    """2-D coordinates of task paths: as they are for m = 2 (the planar arm's X, Y), else in
    the reference's best-fit plane: u and w along its two principal directions [m], about the
    reference's centre."""
    if x_ref.shape[1] == 2:
        return x_ref, x, ["X [m]", "Y [m]"]
    centre = x_ref.mean(axis=0)
    _, _, Vt = np.linalg.svd(x_ref - centre)
    basis = Vt[:2]
    labels = [f"{name} [m] (along ({', '.join(f'{c:.2f}' for c in np.round(axis, 2) + 0.0)}) "
              "in the world)" for name, axis in zip("uw", basis)]
    return (x_ref - centre) @ basis.T, (x - centre) @ basis.T, labels


def plot_task_path(log: RunLog, path: Path, metrics: dict) -> Path:
    ref, actual, labels = plane_coordinates(log.x_ref[:, :3], log.x[:, :3])
    fig, ax = _figure(size=(6.5, 6.5))
    fig.subplots_adjust(left=0.14, right=0.96, bottom=0.1, top=0.88)
    _, ref = decimate(log.t, ref)
    _, actual_d = decimate(log.t, actual)
    ax.plot(ref[:, 0], ref[:, 1], "k--", label="reference")
    ax.plot(actual_d[:, 0], actual_d[:, 1], label="end effector")
    ax.plot(actual[0, 0], actual[0, 1], "o", label="start")
    ax.set(xlabel=labels[0], ylabel=labels[1], title=_title(log, "path", metrics))
    ax.set_aspect("equal", adjustable="datalim")
    _legend(ax)
    ax.grid(True)
    return _save(fig, path)


def plot_task_errors(log: RunLog, path: Path, metrics: dict) -> Path:
    fig, ax = _figure()
    e = log.task_errors()
    t, (e, norm) = _series(log, e, np.linalg.norm(e, axis=1)[:, None])
    for i in range(e.shape[1]):
        ax.plot(t, e[:, i], label=f"e{i + 1} = x{i + 1},ref − x{i + 1}")
    ax.plot(t, norm[:, 0], "k", lw=1, label="|e|")
    ax.set(xlabel="t [s]", ylabel="task error [m]", title=_title(log, "task errors", metrics))
    _legend(ax)
    ax.grid(True)
    return _save(fig, path)


def plot_jobs(log: RunLog, directory: str | Path) -> list:
    """The plots that apply to ``log``, each a callable that draws one PNG file in
    ``directory`` and returns its path (:func:`plot_run` calls them all; the plotting child
    of the command line shares them between two processes)."""
    directory = Path(directory)
    metrics = log.metrics()
    jobs = [(plot_joints, JOINTS), (plot_joint_errors, JOINT_ERRORS)]
    if log.tau is not None:
        jobs.append((plot_torques, TORQUES))
    if log.x is not None:
        jobs += [(plot_task_path, TASK_PATH), (plot_task_errors, TASK_ERRORS)]

    def job(plot, name):
        def draw() -> Path:
            # a title at a fixed height: matplotlib's automatic one measures every tick
            # label first
            with rc_context(RC):
                return plot(log, directory / name, metrics)
        return draw

    return [job(plot, name) for plot, name in jobs]


def plot_run(log: RunLog, directory: str | Path) -> list[Path]:
    """Every plot that applies to ``log``, as PNG files in ``directory``."""
    return [draw() for draw in plot_jobs(log, directory)]


def plot_comparison(runs: list[tuple[str, np.ndarray, np.ndarray]], path: Path,
                    title: str) -> Path:
    """Task error ‖x_ref − x‖ [mm] against time [s] of several runs, one line each:
    ``runs`` holds (label, t, error [m]) with the label naming the law and its RMS."""
    fig, ax = _figure()
    for label, t, error in runs:
        td, ed = decimate(t, error[:, None] * 1e3)
        ax.semilogy(td, ed[:, 0], lw=1.0, label=label)
    ax.set_ylim(bottom=0.5)  # [mm] (each run starts on the reference: 0 at t = 0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("task error [mm]")
    ax.set_title(title, fontsize=10)
    _legend(ax)
    return _save(fig, path)
