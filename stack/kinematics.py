"""Inverse kinematics: the analytic 2R solution and damped-least-squares for any arm."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from stack._checks import as_vector
from stack.errors import InvalidArgument, NotConverged, Unreachable
from stack.task_space import TaskSpace

TWO_PI = 2.0 * np.pi
LIMIT_TOL = 1e-9  # [rad or m]: a value this close outside a limit is put on it
REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


class _Limited(NamedTuple):
    """The joints of a model with one coordinate (nq = nv = 1) that are revolute (wrapped by
    2πk) or have a finite position range: their names, indices in q, limits [rad or m] (±inf:
    none) and whether they are revolute. Continuous joints (nq = 2: cos, sin), free or
    spherical ones, and prismatic ones without limits are absent."""

    names: list
    iq: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    revolute: np.ndarray


def _limited(model: pin.Model) -> _Limited:
    names, iq, revolute = [], [], []
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nq != 1 or joint.nv != 1:
            continue
        k = joint.idx_q
        wraps = joint.shortname() in REVOLUTE
        if wraps or _finite(lower[k], upper[k]):
            names.append(model.names[j])
            iq.append(k)
            revolute.append(wraps)
    iq = np.array(iq, dtype=int)
    lo, hi = lower[iq].copy(), upper[iq].copy()
    free = ~_finite(lo, hi)
    lo[free], hi[free] = -np.inf, np.inf
    return _Limited(names, iq, lo, hi, np.array(revolute, bool))


def _finite(lo, hi):
    """Whether [lo, hi] is a position range (as
    :meth:`stack.model.limits.JointLimits.of` reads it)."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(lo) & np.isfinite(hi) & (np.asarray(hi) - lo < 1e10)


def into_limits(model: pin.Model, q, q_near=None, t=None) -> np.ndarray:
    """``q`` (nq,) or a path of rows (K, nq) with every joint inside its position limits.

    The one rule every IK result goes through: a revolute joint's angle is shifted by 2πk into
    [lower, upper] and, among the shifts that put it there, the one nearest ``q_near`` (the
    previous sample; default: ``q`` itself, or the path's first row) is taken. Along a path the
    rows are first made continuous (each angle the one nearest the previous row: no 2π jumps)
    and one shift per joint is taken for the whole path, nearest ``q_near`` at its first row,
    among those keeping every row inside. Prismatic joints are not shifted; continuous joints
    (nq = 2) and joints without finite limits are left as they are. A value within
    :data:`LIMIT_TOL` of a limit is put on it.

    Raises :class:`Unreachable` where no shift puts the joint inside its limits, naming the
    joint, its angle, its limits and (for a path with times ``t`` [s]) when it leaves them.
    """
    q = np.array(q, dtype=float)
    rows = np.atleast_2d(q)
    lim = _limited(model)
    if lim.iq.size == 0:
        return q
    values = rows[:, lim.iq]
    rev = lim.revolute
    if len(rows) > 1 and rev.any():
        values[:, rev] = np.unwrap(values[:, rev], axis=0)
    first = values[0]
    near = first if q_near is None else np.asarray(q_near, dtype=float)[lim.iq]
    low, high = values.min(axis=0), values.max(axis=0)
    with np.errstate(invalid="ignore"):
        k_lo = np.ceil((lim.lo - LIMIT_TOL - low) / TWO_PI)
        k_hi = np.floor((lim.hi + LIMIT_TOL - high) / TWO_PI)
        k = np.clip(np.round((near - first) / TWO_PI), k_lo, k_hi)
    k = np.where(rev & (k_lo <= k_hi), k, 0.0)
    values = values + TWO_PI * k
    bad = (values < lim.lo - LIMIT_TOL) | (values > lim.hi + LIMIT_TOL)
    if bad.any():
        if rev.any():  # the shift keeping the first row inside, nearest q_near (if any)
            k0_lo = np.ceil((lim.lo - LIMIT_TOL - values[0]) / TWO_PI)
            k0_hi = np.floor((lim.hi + LIMIT_TOL - values[0]) / TWO_PI)
            k0 = np.clip(np.round((near - values[0]) / TWO_PI), k0_lo, k0_hi)
            shift = np.where(rev & bad.any(axis=0) & (k0_lo <= k0_hi), k0, 0.0)
            values = values + TWO_PI * shift
            bad = (values < lim.lo - LIMIT_TOL) | (values > lim.hi + LIMIT_TOL)
        row = int(np.argmax(bad.any(axis=1)))
        i = int(np.argmax(bad[row]))
        raise _outside(lim, i, values[row, i], row, t, len(rows))
    rows[:, lim.iq] = np.clip(values, lim.lo, lim.hi)
    return rows if q.ndim == 2 else rows[0]


def _what(exc: Exception) -> str:
    text = str(exc)
    return text[len("IK puts "):] if text.startswith("IK puts ") else text


def _outside(lim: _Limited, i: int, value: float, row: int, t, n: int) -> Unreachable:
    unit = "rad" if lim.revolute[i] else "m"
    what = f"{lim.names[i]!r} at {value:.6g} {unit}, outside its limits [{lim.lo[i]:.6g}, " \
           f"{lim.hi[i]:.6g}] {unit}"
    if lim.revolute[i]:
        what += " (and so is every angle 2πk away)" if row == 0 else (
            ", and no 2π shift of the whole, continuous reference keeps it inside")
    if n > 1 and row > 0:
        when = f"t = {t[row]:.6g} s" if t is not None else f"sample {row}"
        return Unreachable(f"the IK of the reference leaves the joint limits at {when}: {what}")
    return Unreachable(f"IK puts joint {what}")


def ik_2r(x: float, y: float, a1: float, a2: float, elbow: int = 1) -> np.ndarray:
    """Joint angles (θ1, θ2) [rad] placing a 2R arm's tip at (x, y) [m].

    ``elbow = +1`` takes sin θ2 ≥ 0 (the report's IK2R), ``-1`` the other solution. Raises
    Unreachable outside the annulus |a1 − a2| ≤ r ≤ a1 + a2.
    """
    if elbow not in (1, -1):
        raise InvalidArgument(f"elbow must be +1 or -1, got {elbow!r}")
    r2 = x * x + y * y
    c2 = (r2 - a1 * a1 - a2 * a2) / (2 * a1 * a2)
    if not -1.0 - 1e-12 <= c2 <= 1.0 + 1e-12:
        raise Unreachable(
            f"target ({x:.6g}, {y:.6g}) m is at radius {np.sqrt(r2):.6g} m; reachable radii: "
            f"{abs(a1 - a2):.6g} m to {a1 + a2:.6g} m"
        )
    c2 = min(1.0, max(-1.0, c2))
    s2 = elbow * np.sqrt(1.0 - c2 * c2)
    return np.array([np.arctan2(y, x) - np.arctan2(a2 * s2, a1 + a2 * c2), np.arctan2(s2, c2)])


class TwoLinkGeometry(NamedTuple):
    """A planar 2R arm read off its model: link lengths [m] and zero-angle offsets [rad]."""

    a1: float
    a2: float
    offset1: float
    offset2: float
    base: np.ndarray  # joint 1's position in task coordinates [m]
    model: pin.Model | None = None  # whose joint limits :meth:`ik` keeps (None: none)

    @classmethod
    def from_task(cls, task: TaskSpace) -> TwoLinkGeometry:
        model = task.robot.model
        if task.kind != "planar" or model.nv != 2 or model.nq != 2 or model.njoints != 3:
            raise InvalidArgument(
                f"analytic 2R IK needs a planar arm with 2 revolute joints (with limits); "
                f"{task.robot.name!r} has nq = {model.nq}, nv = {model.nv} and task kind "
                f"{task.kind!r}: use ik_dls"
            )
        data = model.createData()
        q0 = pin.neutral(model)
        pin.forwardKinematics(model, data, q0)
        p1 = task.S @ data.oMi[1].translation
        p2 = task.S @ data.oMi[2].translation
        tip = task.S @ pin.updateFramePlacement(model, data, task.frame_id).translation
        d1, d2 = p2 - p1, tip - p2
        off1 = np.arctan2(d1[1], d1[0])
        return cls(
            float(np.linalg.norm(d1)),
            float(np.linalg.norm(d2)),
            float(off1),
            float(np.arctan2(d2[1], d2[0]) - off1),
            p1,
            model,
        )

    def ik(self, x, elbow: int = 1) -> np.ndarray:
        """Joint angles [rad] placing the tip at ``x`` [m], inside the model's joint limits
        (:func:`into_limits`: the angle 2πk away that is inside them, nearest the raw one)."""
        x = as_vector("x", x, 2) - self.base
        th = ik_2r(x[0], x[1], self.a1, self.a2, elbow)
        q = np.array([th[0] - self.offset1, th[1] - self.offset2])
        return q if self.model is None else into_limits(self.model, q)

    def ik_many(self, x: np.ndarray, elbow: int = 1) -> np.ndarray:
        """:meth:`ik` of every row of ``x`` (K, 2) [m] at once → (K, 2) [rad], the raw angles
        (a path's rows go through :func:`into_limits` together, to stay continuous).

        Raises :class:`Unreachable` for the first unreachable row; its ``index`` says which.
        """
        if elbow not in (1, -1):
            raise InvalidArgument(f"elbow must be +1 or -1, got {elbow!r}")
        d = np.asarray(x, dtype=float) - self.base
        a1, a2 = self.a1, self.a2
        r2 = d[:, 0] ** 2 + d[:, 1] ** 2
        c2 = (r2 - a1 * a1 - a2 * a2) / (2 * a1 * a2)
        bad = ~((-1.0 - 1e-12 <= c2) & (c2 <= 1.0 + 1e-12))
        if bad.any():
            k = int(np.argmax(bad))
            error = Unreachable(
                f"target ({x[k][0]:.6g}, {x[k][1]:.6g}) m is at radius {np.sqrt(r2[k]):.6g} m; "
                f"reachable radii: {abs(a1 - a2):.6g} m to {a1 + a2:.6g} m"
            )
            error.index = k
            raise error
        c2 = np.clip(c2, -1.0, 1.0)
        s2 = elbow * np.sqrt(1.0 - c2 * c2)
        th1 = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(a2 * s2, a1 + a2 * c2)
        return np.column_stack((th1 - self.offset1, np.arctan2(s2, c2) - self.offset2))


def reach(task: TaskSpace) -> tuple[np.ndarray, float]:
    """(the first moving joint's position in task coordinates [m], the arm's reach [m]).

    The reach is the length of the chain from that joint to the tracked frame: the sum of the
    distances between consecutive joint origins and from the last one to the frame, at the
    neutral configuration (the farthest any configuration can put the frame from that joint).
    """
    robot = task.robot
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    frame = pin.updateFramePlacement(model, data, task.frame_id)
    chain, joint = [], model.frames[task.frame_id].parentJoint
    while joint > 0:
        chain.append(joint)
        joint = model.parents[joint]
    points = [data.oMi[j].translation for j in reversed(chain)] + [frame.translation]
    length = float(sum(np.linalg.norm(b - a) for a, b in zip(points, points[1:])))
    base = task.S @ points[0] if task.kind != "pose" else points[0]
    return base, max(length, 1e-9)


def ik_dls(
    task: TaskSpace,
    x_target,
    q0=None,
    *,
    tol: float = 1e-10,
    max_iter: int = 200,
    damping: float = 1e-6,
    restarts: int = 8,
    seed: int = 0,
    within_limits: bool = True,
) -> np.ndarray:
    """Configuration placing the task coordinates at ``x_target`` by damped least squares.

    Levenberg-Marquardt: q ← q ⊕ Jᵀ(JJᵀ + λ²I)⁻¹(x_target − x(q)), λ² starting at ``damping``
    [m²], shrunk after a step that lowers the error and grown after one that does not; steps are
    capped at 0.5 rad. Starts from ``q0`` (default: the robot's home), then from up to
    ``restarts`` seeded random configurations within the joint limits, until
    |x_target − x(q)| < ``tol`` [m]. Raises NotConverged with the best residual otherwise (an
    unreachable target ends here). Joints without limits (continuous, nq ≠ nv) restart from
    angles in [−π, π) about the neutral configuration.

    With ``within_limits`` (the default) a solution goes through :func:`into_limits` (each
    revolute angle shifted by 2πk into its limits, nearest ``q0``); one with no such shift
    counts as not found and the next start is tried. If every start that converged ended
    outside the limits, raises :class:`Unreachable` naming the joint, its angle and limits.
    """
    robot = task.robot
    x_target = task.check_x(x_target, "x_target")
    q = robot.home.copy() if q0 is None else robot.check_q(q0, "q0")
    model, data = robot.model, robot.model.createData()
    zero = np.zeros(robot.nv)
    eye = np.eye(task.m)
    rng = np.random.default_rng(seed)
    best, outside = np.inf, None
    q_near = q.copy()

    def residual(q):
        st = task.evaluate(model, data, q, zero)
        return task.error(x_target, st.x), st.J

    for attempt in range(restarts + 1):
        if attempt:
            q = random_start(model, rng)
        e, J = residual(q)
        err, lam2 = float(np.linalg.norm(e)), damping
        for _ in range(max_iter):
            if err < tol:
                break
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * eye, e)
            norm = np.linalg.norm(dq)
            if norm > 0.5:
                dq *= 0.5 / norm
            q_new = pin.integrate(model, q, dq)
            e_new, J_new = residual(q_new)
            err_new = float(np.linalg.norm(e_new))
            if err_new < err:
                q, e, J, err, lam2 = q_new, e_new, J_new, err_new, max(lam2 * 0.1, damping)
            else:
                lam2 *= 10.0
                if lam2 > 1e6:
                    break
        if err < tol:
            if not within_limits:
                return q
            try:
                return into_limits(model, q, q_near)
            except Unreachable as exc:
                outside = outside or exc
                continue
        best = min(best, err)
    if outside is not None:
        raise Unreachable(
            f"IK reaches {x_target.tolist()} m only outside the joint limits from "
            f"{restarts + 1} start(s): {_what(outside)}"
        )
    raise NotConverged(
        f"numerical IK did not reach {x_target.tolist()} m from {restarts + 1} starts "
        f"(best residual {best:.3g} m > tol {tol:g} m): the target may be outside the workspace"
    )


def random_start(model: pin.Model, rng: np.random.Generator) -> np.ndarray:
    """A random configuration inside the joint limits (clipped to ±π) where nq = nv; angles in
    [−π, π) about the neutral configuration otherwise (continuous joints)."""
    if model.nq != model.nv:
        return pin.integrate(model, pin.neutral(model), rng.uniform(-np.pi, np.pi, model.nv))
    lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, np.pi)
    return rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi))


def ik_solutions(task: TaskSpace, x_target, q0=None, *, starts: int = 4, tol: float = 1e-10,
                 seed: int = 0) -> list[np.ndarray]:
    """The distinct IK solutions inside the joint limits (:func:`into_limits`, nearest ``q0``)
    that :func:`ik_dls` finds from ``q0`` (default: home) and from ``starts`` seeded random
    configurations: the one continued from ``q0`` first (where it converged inside them), then
    the others nearest ``q0`` first (by |q ⊖ q0| [rad]). Raises what ik_dls raised from ``q0``
    when none is found."""
    robot = task.robot
    model = robot.model
    q0 = robot.home.copy() if q0 is None else robot.check_q(q0, "q0")
    rng = np.random.default_rng(seed)
    found, first, continued = [], None, []
    for i in range(starts + 1):
        try:
            q = ik_dls(task, x_target, q0 if i == 0 else random_start(model, rng), tol=tol,
                       restarts=0, within_limits=False)
            q = into_limits(model, q, q0)
        except (NotConverged, Unreachable) as exc:
            first = first or exc
            continue
        if i == 0:
            continued.append(q)
        elif all(np.linalg.norm(pin.difference(model, q, other)) > 1e-6
                 for other in continued + found):
            found.append(q)
    if not (continued or found):
        raise first
    return continued + sorted(found, key=lambda q: np.linalg.norm(pin.difference(model, q0, q)))
