"""PNG plots of a sweep (matplotlib, Agg backend).

``heatmap.png``      (two or more swept parameters) the stability/performance map over the
                     first two: the tracked space's RMS error (task_rms where a task space is
                     used, else joint_rms; or ``metric``) on a log colour scale; a cell with
                     several points (more than two parameters swept) shows the worst (largest)
                     value. Diverged points have no colour (grey: their metrics cover only the
                     run up to the divergence) and an x; a hollow circle marks a point where
                     the linear verdict disagrees with the simulation (linear_stable = True but
                     diverged, or linear_stable = False and bounded), a grey square one that
                     failed without metrics. Random sweeps give a scatter of the points.
``sensitivity.png``  the metric against the first swept parameter: one curve (grid) when one
                     parameter is swept, one curve per value of the second otherwise (worst
                     case over the others); random sweeps: one scatter panel per parameter.
                     Points without a value are marked along the top edge.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from stack.output.atomic import atomic_path  # noqa: E402
from stack.sweep.grid import PARAMETERS  # noqa: E402


def _save(fig, path: Path) -> None:
    """Write the figure as PNG whole or not at all, then free it."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)


def axis_label(parameter: str, gain_units: dict | None = None) -> str:
    """A swept parameter's axis label with its unit: the law's for a gain (``gain_units``),
    else as its --help text states it."""
    if gain_units and parameter in gain_units:
        return f"{parameter} [{gain_units[parameter]}]"
    text = PARAMETERS.get(parameter, "")
    unit = text[text.rfind("["):] if text.endswith("]") else ""
    return f"{parameter} {unit}".strip()


LABELS = {
    "joint_rms": "joint RMS error [rad]",
    "joint_max": "joint max error [rad]",
    "joint_final": "joint final error [rad]",
    "joint_steady_state": "joint steady-state error [rad]",
    "task_rms": "task RMS error [m]",
    "task_max": "task max error [m]",
    "task_final": "task final error [m]",
    "task_steady_state": "task steady-state error [m]",
    "settling_time": "settling time [s]",
    "effort": "effort [N²·m²·s]",
    "saturated_time": "time saturated [s]",
    "max_real_eig": "max Re λ [1/s]",
}


def tracked_metric(rows: list[dict]) -> str:
    """task_rms where any point has a task space, else joint_rms."""
    return "task_rms" if any(r.get("task_rms") is not None for r in rows) else "joint_rms"


def _value(row: dict, metric: str) -> float:
    """The plotted value: NaN for a diverged run (its metrics cover only the run up to the
    divergence) except for the linear ``max_real_eig``."""
    if row.get("diverged") and metric != "max_real_eig":
        return np.nan
    v = row.get(metric)
    return float(v) if v is not None and np.isfinite(v) else np.nan


def _failed(row: dict) -> bool:
    return row.get("diverged") is None


def _disagrees(row: dict) -> bool:
    lin, div = row.get("linear_stable"), row.get("diverged")
    return lin is not None and div is not None and bool(lin) == bool(div)


def _norm(values: np.ndarray, log: bool):
    finite = values[np.isfinite(values)]
    if log:
        positive = finite[finite > 0]
        if len(positive):
            lo, hi = positive.min(), positive.max()
            return LogNorm(lo, hi if hi > lo else lo * 10)
    if len(finite):
        lo, hi = finite.min(), finite.max()
        return Normalize(lo, hi if hi > lo else lo + 1)
    return Normalize(0, 1)


def _edges(values: np.ndarray) -> np.ndarray:
    if len(values) == 1:
        w = 0.5 * abs(values[0]) or 0.5
        return np.array([values[0] - w, values[0] + w])
    mid = 0.5 * (values[1:] + values[:-1])
    return np.r_[2 * values[0] - mid[0], mid, 2 * values[-1] - mid[-1]]


def _legend(ax, kinds: set, handles: list | None = None) -> None:
    handles = list(handles or [])
    if "diverged" in kinds:
        handles.append(Line2D([], [], ls="", marker="x", color="k", ms=9, mew=2,
                              label="diverged (simulation)"))
    if "disagree" in kinds:
        handles.append(Line2D([], [], ls="", marker="o", mfc="none", mec="magenta", ms=13,
                              mew=2, label="linear verdict ≠ simulation"))
    if "failed" in kinds:
        handles.append(Line2D([], [], ls="", marker="s", mfc="none", mec="grey", ms=11, mew=2,
                              label="failed (see the error column)"))
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0, -0.13), ncol=3,
                  fontsize=8, frameon=False)


def _mark(ax, x, y, rows) -> set:
    """Markers of ``rows`` at (x, y); y None: at the top of the axes (no finite value)."""
    kinds = set()
    kw = {} if y is not None else {"transform": ax.get_xaxis_transform(), "clip_on": False}
    if y is None:
        kinds.add("top")
    y = 0.95 if y is None else y
    if any(r.get("diverged") for r in rows):
        ax.plot(x, y, "x", color="k", ms=9, mew=2, **kw)
        kinds.add("diverged")
    if any(_disagrees(r) for r in rows):
        ax.plot(x, y, "o", mfc="none", mec="magenta", ms=13, mew=2, **kw)
        kinds.add("disagree")
    if rows and all(_failed(r) for r in rows):
        ax.plot(x, y, "s", mfc="none", mec="grey", ms=11, mew=2, **kw)
        kinds.add("failed")
    return kinds


def _headroom(ax, kinds: set) -> None:
    """Room at the top of a curve plot for the markers of points without a value."""
    if "top" not in kinds:
        return
    lo, hi = ax.get_ylim()
    if ax.get_yscale() == "log" and lo > 0:
        ax.set_ylim(lo, hi * (hi / lo) ** 0.15)
    else:
        ax.set_ylim(lo, hi + 0.15 * (hi - lo))


def plot_heatmap(
    rows: list[dict], parameters: list[str], path: Path, *, mode: str = "grid",
    metric: str | None = None, title: str = "", gain_units: dict | None = None,
) -> Path:
    """The stability/performance map over ``parameters[0]`` (x) and ``parameters[1]`` (y)."""
    metric = metric or tracked_metric(rows)
    px, py = parameters[0], parameters[1]
    log = metric != "max_real_eig"
    fig, ax = plt.subplots(figsize=(7.5, 6))
    kinds: set = set()
    if mode == "grid":
        xs = np.array(sorted({r[px] for r in rows}))
        ys = np.array(sorted({r[py] for r in rows}))
        Z = np.full((len(ys), len(xs)), np.nan)
        cells: dict = {}
        for r in rows:
            i, j = int(np.searchsorted(ys, r[py])), int(np.searchsorted(xs, r[px]))
            cells.setdefault((i, j), []).append(r)
            v = _value(r, metric)
            if np.isfinite(v):
                Z[i, j] = v if np.isnan(Z[i, j]) else max(Z[i, j], v)
        norm = _norm(Z, log)
        if isinstance(norm, LogNorm):
            Z = np.where(np.isfinite(Z) & (Z <= 0), norm.vmin, Z)
        ax.set_facecolor("0.85")
        mesh = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(Z), norm=norm,
                             cmap="viridis", shading="flat")
        for (i, j), group in cells.items():
            kinds |= _mark(ax, xs[j], ys[i], group)
        ax.set_xticks(xs if len(xs) <= 12 else ax.get_xticks())
        ax.set_yticks(ys if len(ys) <= 12 else ax.get_yticks())
        ax.set_xlim(_edges(xs)[[0, -1]])
        ax.set_ylim(_edges(ys)[[0, -1]])
    else:
        x = np.array([r[px] for r in rows])
        y = np.array([r[py] for r in rows])
        c = np.array([_value(r, metric) for r in rows])
        norm = _norm(c, log)
        if isinstance(norm, LogNorm):
            c = np.where(np.isfinite(c) & (c <= 0), norm.vmin, c)
        ok = np.isfinite(c)
        mesh = ax.scatter(x[ok], y[ok], c=c[ok], norm=norm, cmap="viridis", s=60)
        for xi, yi, r in zip(x, y, rows):
            kinds |= _mark(ax, xi, yi, [r])
    fig.colorbar(mesh, ax=ax, label=LABELS.get(metric, metric) + (" (log)" if log else ""))
    more = f"; worst case over {', '.join(parameters[2:])}" if len(parameters) > 2 else ""
    ax.set(xlabel=axis_label(px, gain_units), ylabel=axis_label(py, gain_units),
           title=title or f"{LABELS.get(metric, metric)} over {px} × {py}{more}")
    _legend(ax, kinds)
    fig.tight_layout()
    _save(fig, path)
    return path


def plot_sensitivity(
    rows: list[dict], parameters: list[str], path: Path, *, mode: str = "grid",
    metric: str | None = None, title: str = "", gain_units: dict | None = None,
) -> Path:
    """``metric`` against ``parameters[0]``, a curve per value of ``parameters[1]``."""
    metric = metric or tracked_metric(rows)
    log = metric != "max_real_eig"
    px = parameters[0]
    kinds: set = set()
    if mode == "grid":
        fig, ax = plt.subplots(figsize=(8, 5))
        xs = np.array(sorted({r[px] for r in rows}))
        groups: dict = {}
        if len(parameters) > 1:
            py = parameters[1]
            for r in rows:
                groups.setdefault(r[py], []).append(r)
        else:
            py, groups = None, {None: rows}
        curves: list = []
        for key in sorted(groups, key=lambda k: (k is None, k)):
            group = groups[key]
            y = np.full(len(xs), np.nan)
            at: dict = {}
            for r in group:
                j = int(np.searchsorted(xs, r[px]))
                at.setdefault(j, []).append(r)
                v = _value(r, metric)
                if np.isfinite(v):
                    y[j] = v if np.isnan(y[j]) else max(y[j], v)
            label = f"{py} = {key:g}" if py is not None else metric
            (line,) = ax.plot(xs, y, "-o", ms=4, label=label)
            curves.append(line)
            for j, g in at.items():
                kinds |= _mark(ax, xs[j], y[j] if np.isfinite(y[j]) else None, g)
        if log and np.any(np.array([_value(r, metric) for r in rows]) > 0):
            ax.set_yscale("log")
        ax.set(xlabel=axis_label(px, gain_units), ylabel=LABELS.get(metric, metric))
        ax.grid(True, which="both", alpha=0.4)
        _headroom(ax, kinds)
        if len(parameters) == 1:
            curves = []
        more = f" (worst case over {', '.join(parameters[2:])})" if len(parameters) > 2 else ""
        ax.set_title(title or f"sensitivity of {metric} to {px}{more}")
        handles_ax = ax
    else:
        n = len(parameters)
        fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 4.5), squeeze=False)
        vals = np.array([_value(r, metric) for r in rows])
        for ax, p in zip(axes[0], parameters):
            x = np.array([r[p] for r in rows])
            ok = np.isfinite(vals)
            ax.plot(x[ok], vals[ok], "o", ms=4)
            for xi, vi, r in zip(x, vals, rows):
                kinds |= _mark(ax, xi, vi if np.isfinite(vi) else None, [r])
            if log and np.any(vals[ok] > 0):
                ax.set_yscale("log")
            ax.set(xlabel=axis_label(p, gain_units), ylabel=LABELS.get(metric, metric))
            ax.grid(True, which="both", alpha=0.4)
            _headroom(ax, kinds)
        fig.suptitle(title or f"sensitivity of {metric} (random samples)")
        handles_ax, curves = axes[0][0], []
    _legend(handles_ax, kinds, curves)
    fig.tight_layout()
    _save(fig, path)
    return path


def plot_sweep(rows, parameters, directory, *, mode="grid", metric=None,
               gain_units=None) -> list[Path]:
    """The sweep's plots into ``directory``: heatmap.png (≥ 2 parameters), sensitivity.png;
    ``gain_units`` (the law's, by gain flag) label the gain axes."""
    directory = Path(directory)
    paths = []
    if not rows:
        return paths
    if len(parameters) >= 2:
        paths.append(plot_heatmap(rows, parameters, directory / "heatmap.png", mode=mode,
                                  metric=metric, gain_units=gain_units))
    paths.append(plot_sensitivity(rows, parameters, directory / "sensitivity.png", mode=mode,
                                  metric=metric, gain_units=gain_units))
    return paths
