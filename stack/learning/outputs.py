"""What ``scripts/learn.py`` writes: ``residual.npz`` (the arrays a prediction needs, no
pickle), ``report.json`` (the fit's figures) and ``residual_heldout.png`` (predicted against
measured held-out residuals, ±2σ̂)."""

from __future__ import annotations

import json
from pathlib import Path

from stack.learning.residual import FILE
from stack.output.atomic import atomic_path, write_text

__all__ = ["OUTPUTS", "write_outputs"]

OUTPUTS = (FILE, "report.json", "residual_heldout.png")


def write_outputs(fit, out: Path, *, plot: bool = True) -> list[Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [fit.model.save(out / FILE)]
    report = {k: v for k, v in fit.model.meta.items() if k != "fit"} | fit.report
    written.append(write_text(out / "report.json", json.dumps(report, indent=2)))
    if plot:
        written.append(_plot(fit, out / "residual_heldout.png"))
    return written


def _plot(fit, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, nv = fit.heldout, fit.model.nv
    fig, axes = plt.subplots(1, nv, figsize=(3.2 * nv + 0.6, 3.4), squeeze=False)
    for j, ax in enumerate(axes[0]):
        measured, predicted, sigma = h["measured"][:, j], h["predicted"][:, j], h["sigma"][:, j]
        ax.errorbar(measured, predicted, yerr=2 * sigma, fmt=".", ms=2, lw=0.5, color="C0",
                    ecolor="0.7")
        lo, hi = float(min(measured.min(), predicted.min())), float(max(measured.max(),
                                                                         predicted.max()))
        ax.plot([lo, hi], [lo, hi], "-", color="0.3", lw=0.8)
        rms = fit.report["heldout_rms"]
        within = fit.report["calibration"]["within_2_sigma"][j]
        ax.set_title(f"joint {j + 1}: RMS {rms['before'][j]:.3g} → {rms['after'][j]:.3g} N·m\n"
                     f"{100 * within:.0f} % within 2σ̂", fontsize=9)
        ax.set_xlabel("measured r [N·m]")
        ax.set_ylabel("predicted r̂ ± 2σ̂ [N·m]")
    fig.suptitle(f"{fit.model.meta.get('model', '')}: held-out residuals "
                 f"({len(h['t'])} samples, M = {fit.model.size})", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path
