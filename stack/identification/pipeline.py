"""Identification end to end: excite, record, estimate, make consistent, check on held-out data.

:func:`identify` runs the experiment on a simulated plant (or reads an earlier run's log) and
returns an :class:`Identification`; :func:`write_outputs` writes ``identified.urdf``,
``parameters.csv``, ``report.json`` and ``torques_heldout.png``.

Held-out data. From a simulation: a second excitation (a random Fourier series of the next
seed, not optimised) recorded and differentiated the same way, with noise of the next seed.
From a log: its last :data:`HELD_OUT` fraction (the fit takes the rest). The torque RMS [N·m]
of the identified model and of the nominal one (the URDF's inertias and ``<dynamics>``) are
measured on it against the measured torques.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stack.errors import InvalidArgument
from stack.identification.consistent import consistent_parameters
from stack.identification.estimate import derivatives, estimate
from stack.identification.excitation import FourierExcitation, optimise_excitation
from stack.identification.experiment import record
from stack.identification.regressor import base_parameters, model_parameters, regressor_rows
from stack.identification.urdf_out import identified_urdf
from stack.output.atomic import write_text

__all__ = ["Identification", "Options", "identify", "write_outputs"]

HELD_OUT = 0.3
ACCELERATION = 5.0  # the excitation's acceleration limit at --limit-scale 1 [rad/s²]
NOISY_CUTOFF = 20.0  # [Hz]: the filter's default when the data are noisy


@dataclass
class Options:
    duration: float = 10.0  # [s] of excitation
    dt: float = 1e-3  # sampling period [s]
    harmonics: int = 5
    period: float = 10.0  # [s]
    noise: tuple = (0.0, 0.0)  # σ_q [rad], σ_τ [N·m]
    cutoff: float | None = None  # [Hz]; None: none for noise-free data, NOISY_CUTOFF otherwise
    seed: int = 0
    maxiter: int = 60  # of the excitation's optimisation
    limit_scale: float = 1.0

    def filter_cutoff(self, noisy: bool) -> float | None:
        return self.cutoff if self.cutoff is not None else (NOISY_CUTOFF if noisy else None)


@dataclass
class Identification:
    robot: object
    base: object
    estimate: object
    fit: dict
    report: dict
    heldout: dict  # t, tau measured, identified, nominal
    true_beta: np.ndarray | None = None
    excitation: dict = field(default_factory=dict)


def _torques(model, theta, q, v, a):
    return (regressor_rows(model, q, v, a) @ theta).reshape(len(q), model.nv)


def identify(robot, plant=None, options: Options | None = None, log=None) -> Identification:
    """Identify ``robot``'s parameters from ``plant`` (a simulation) or from ``log`` (a dict
    with ``t``, ``q``, ``tau`` and ``dt``, e.g. an earlier run's log.npz)."""
    o = options or Options()
    base = base_parameters(robot.model)
    report: dict = {"robot": robot.name, "rank_tolerance": "1e-8 × the largest pivot",
                    "base_parameters": base.rank, "options": {
                        k: getattr(o, k) for k in ("duration", "dt", "harmonics", "period",
                                                   "noise", "seed", "limit_scale")}}
    excitation_info: dict = {}
    if log is None:
        if plant is None:
            raise InvalidArgument("identify needs a plant to excite or a log to read")
        limits = plant.limits
        excitation, excitation_info = optimise_excitation(
            robot, limits, base.columns, harmonics=o.harmonics, period=o.period, seed=o.seed,
            maxiter=o.maxiter, a_max=ACCELERATION * o.limit_scale)
        excitation_info["coefficients"] = excitation.coefficients().tolist()
        rec = record(plant, excitation, o.duration, o.dt, noise=o.noise, seed=o.seed)
        t, q_meas, tau_meas, dt = rec.t, rec.q, rec.tau, rec.dt
        held = _held_out_recording(robot, plant, limits, base, o)
        noisy = any(x > 0 for x in o.noise)
    else:
        t, q_meas, tau_meas, dt = (np.asarray(log[k], dtype=float) for k in ("t", "q", "tau",
                                                                              "dt"))
        dt = float(dt)
        cut = int(len(t) * (1.0 - HELD_OUT))
        held = (t[cut:], q_meas[cut:], tau_meas[cut:])
        t, q_meas, tau_meas = t[:cut], q_meas[:cut], tau_meas[:cut]
        noisy = True  # a log's torques are held over each period: filter them
    cutoff = o.filter_cutoff(noisy)
    start = time.perf_counter()
    keep, q, v, a, tau = derivatives(t, q_meas, tau_meas, dt, cutoff)
    est = estimate(robot.model, base, q[keep], v[keep], a[keep], tau[keep])
    fit = consistent_parameters(robot.model, base, est.beta, est.sigma)
    elapsed = time.perf_counter() - start
    # held-out torques: measured, identified, nominal
    ht, hq, htau = held
    hkeep, q2, v2, a2, tau2 = derivatives(ht, hq, htau, dt, cutoff)
    if not hkeep.any():  # (its RMS would be NaN: no figure to report)
        raise InvalidArgument(f"the held-out part ({len(ht)} samples, {ht[-1] - ht[0]:.3g} s) "
                              "has no sample to check the fit on (each is within the edges "
                              "or at rest): record longer")
    nominal = model_parameters(robot.model, robot.model.damping, robot.model.friction)
    args = (q2[hkeep], v2[hkeep], a2[hkeep])
    predicted = _torques(robot.model, fit["theta"], *args)
    predicted_nominal = _torques(robot.model, nominal, *args)
    measured = tau2[hkeep]
    report.update({
        "samples_used": int(keep.sum()), "samples": int(len(t)), "filter_cutoff_hz": cutoff,
        "condition_number": est.condition, "fit_residual_rms": est.residual_rms,
        "joint_residual_sigma": est.joint_sigma.tolist(),
        "consistent_fit_base_residual": fit["base_residual"],
        "consistent_fit_success": fit["success"],
        "friction_clipped": fit["friction_clipped"],
        "identification_time_s": elapsed,
        "heldout_torque_rms": {
            "identified": float(np.sqrt(np.mean((predicted - measured) ** 2))),
            "nominal": float(np.sqrt(np.mean((predicted_nominal - measured) ** 2))),
            "samples": int(hkeep.sum())},
        "excitation": {k: v for k, v in excitation_info.items() if k != "coefficients"},
    })
    true_beta = None
    if plant is not None and log is None:
        true_beta = base.of(model_parameters(plant.model, plant.friction.b, plant.friction.c))
        rel = np.abs(est.beta - true_beta) / np.abs(true_beta).max()
        report["true_base_error"] = {"max_relative_to_largest": float(rel.max())}
        if noisy:  # (noise-free, σ is round-off and the rate means nothing)
            report["true_base_error"]["within_3_sigma"] = float(np.mean(
                np.abs(est.beta - true_beta) <= 3 * est.sigma))
    return Identification(robot, base, est, fit, report,
                          {"t": ht[hkeep], "measured": measured, "identified": predicted,
                           "nominal": predicted_nominal}, true_beta, excitation_info)


def _held_out_recording(robot, plant, limits, base, o: Options):
    """A random (not optimised) excitation of the next seed, recorded with the next noise."""
    rng = np.random.default_rng(o.seed + 1)
    scale = 0.3 * np.where(np.isfinite(limits.v_max), limits.v_max, 2.0) / o.harmonics
    a = rng.normal(0, 1, (robot.nv, o.harmonics)) * scale[:, None]
    b = rng.normal(0, 1, (robot.nv, o.harmonics)) * scale[:, None]
    excitation = FourierExcitation(robot.home, a, b, o.period)
    rec = record(plant, excitation, min(o.duration, o.period), o.dt, noise=o.noise,
                 seed=o.seed + 1)
    return rec.t, rec.q, rec.tau


def write_outputs(result: Identification, out: Path, *, plot: bool = True) -> list[Path]:
    """identified.urdf, parameters.csv, report.json (and torques_heldout.png)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    est, fit = result.estimate, result.fit
    written = [identified_urdf(result.robot, fit["inertias"], fit["b"], fit["c"],
                               out / "identified.urdf")]
    lines = ["name,value,sigma,relative_sigma" + (",true" if result.true_beta is not None
                                                   else "")]
    for i, name in enumerate(result.base.names):
        row = [name, repr(float(est.beta[i])), repr(float(est.sigma[i])),
               repr(float(est.sigma[i] / abs(est.beta[i])) if est.beta[i] else float("inf"))]
        if result.true_beta is not None:
            row.append(repr(float(result.true_beta[i])))
        lines.append(",".join(row))
    written.append(write_text(out / "parameters.csv", "\n".join(lines) + "\n"))
    written.append(write_text(out / "report.json", json.dumps(result.report, indent=2)))
    if plot:
        written.append(_plot(result, out / "torques_heldout.png"))
    return written


def _plot(result: Identification, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, nv = result.heldout, result.robot.nv
    fig, axes = plt.subplots(nv, 1, figsize=(8, 1.6 * nv + 1), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(h["t"], h["measured"][:, j], ".", ms=2, color="0.3", label="measured")
        ax.plot(h["t"], h["identified"][:, j], ".", ms=2, color="C0", label="identified")
        ax.plot(h["t"], h["nominal"][:, j], ".", ms=2, color="C3", label="nominal")
        ax.set_ylabel(f"τ{j + 1} [N·m]")
    axes[0, 0].legend(loc="upper right", ncol=3, fontsize=8, markerscale=4)
    axes[-1, 0].set_xlabel("t [s] (held-out samples)")
    rms = result.report["heldout_torque_rms"]
    fig.suptitle(f"{result.robot.name}: held-out torques, RMS identified "
                 f"{rms['identified']:.3g} N·m, nominal {rms['nominal']:.3g} N·m", fontsize=10)
    fig.tight_layout()
    from stack.output.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path
