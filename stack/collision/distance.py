"""Signed distances between the arm's collision geometry, itself and the world's obstacles,
and their Jacobians: what the plant reports at every step and what a law constrains.

Per pair k of geometries (a, b) coal gives the signed distance d_k [m] (negative: the
penetration depth, by EPA; the arm's meshes are convex hulls, :mod:`stack.collision.geometry`),
the witness points p_a, p_b [m] (world frame) and the unit normal n from a to b, with
p_b − p_a = d_k n. Its rate is the normal component of the witness points' relative velocity:

    ḋ_k = n · (J_b(p_b) − J_a(p_a)) v = J_d v,

J_x(p) = J_v − [p]× J_ω the linear Jacobian at point p of the body of geometry x, from its
joint's Jacobian J = [J_v; J_ω] in the world frame about the world's origin (Pinocchio's
``data.J`` after ``computeJointJacobians``, the columns of the joint's support; zero for an
obstacle, fixed in the world): n · J_x(p) v = [n; p × n] · J v. :meth:`Collision.rows` gives
(d, n, J_d) for the pairs within an influence distance: the rows of a velocity damper
ḋ ≥ −ξ (d − d_s)/(d_i − d_s). Given v it also gives J̇_d v, the normal component of the witness
points' relative acceleration at a = 0 with each point fixed on its body: with the spatial
velocity V = (v_o, ω) = J v and its rate A = (a_o, α) = J̇ v (``data.dJ``) at the origin,
ṗ = v_o + ω × p and p̈ = a_o + α × p + ω × ṗ.

Only the pairs that can matter get coal's exact distance (a broad phase,
:mod:`stack.collision.bounds`): each geometry's bounding sphere gives every pair a lower bound,
from one forward-kinematics pass. :meth:`Collision.rows` computes the pairs whose bound is below
the influence distance; :meth:`Collision.closest` the pairs in order of their bounds until the
next bound exceeds the smallest distance found, so its d_min is the exact minimum over all
pairs. :meth:`Collision.distances` computes every pair, and so do the others with fewer than
:data:`BROAD_PHASE_PAIRS` pairs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from stack.collision.bounds import SphereBounds
from stack.collision.geometry import arm_geometry, self_pairs
from stack.collision.obstacles import Obstacle, obstacles_of
from stack.errors import InvalidArgument
from stack.model.robot import Robot

DEFAULT_MARGIN = 0.01  # [m]: the safety margin a run is measured against unless given
GJK_TOLERANCE = 1e-12  # [m]: coal's GJK/EPA stopping tolerance (its default, 1e-6, leaves
# noise of ~1e-9 m in d; this costs no more time on the Panda, measured)
BROAD_PHASE_PAIRS = 16  # fewer pairs than this are all computed: the bounds' fixed cost
# (~15 µs, NumPy calls) is more than coal's distances (the 2-link arm's 5 pairs: 4 µs, measured)
_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis, broadcast (np.cross costs ~30 µs a call in these sizes)."""
    return np.einsum("ijk,...j,...k->...i", _LEVI_CIVITA, a, b)


def support_mask(model: pin.Model) -> np.ndarray:
    """(njoints, nv): 1 in the velocity columns of the joints that move joint j (its
    support), 0 elsewhere (all 0 for the world)."""
    mask = np.zeros((model.njoints, model.nv))
    for j in range(1, model.njoints):
        for s in model.supports[j]:
            if s > 0:
                joint = model.joints[s]
                mask[j, joint.idx_v: joint.idx_v + joint.nv] = 1.0
    return mask


def witness_wrenches(ends: np.ndarray, n: np.ndarray) -> np.ndarray:
    """W = [n; p × n] (2, m, 6) at each side's witness point p (``ends`` (2, m, 3) [m], world
    frame; normals ``n`` (m, 3)): n · J_x(p) v = W · J v with J Pinocchio's world-frame joint
    Jacobian (``data.J``) masked to side x's support (:func:`support_mask`), so that a pair's
    row is J_d = (W_b · J) ∘ mask_b − (W_a · J) ∘ mask_a."""
    return np.concatenate((np.broadcast_to(n, ends.shape), _cross(ends, n)), axis=-1)


def witness_wrench(p, n) -> np.ndarray:
    """W = [n; p × n] (6,) at one witness point p [m] with normal n (each a 3-vector): what
    :func:`witness_wrenches` gives for many, written with scalars (at one point NumPy's
    array calls cost more than the arithmetic: the mpc law's distance residual takes its
    rows one by one, :mod:`stack.controllers.mpc.distance`)."""
    return np.array([n[0], n[1], n[2], p[1] * n[2] - p[2] * n[1], p[2] * n[0] - p[0] * n[2],
                     p[0] * n[1] - p[1] * n[0]])


@dataclass(frozen=True)
class Rows:
    """The pairs within the influence distance at q: their ``index`` among the pairs,
    signed distances ``d`` (m,) [m], normals ``n`` (m, 3) and Jacobian rows ``J`` (m, nv)
    [m/rad]: ḋ = J v; given v, the rates ``d_dot`` (m,) [m/s] = J v and ``drift`` (m,)
    [m/s²] = J̇ v (else None)."""

    index: np.ndarray
    d: np.ndarray
    n: np.ndarray
    J: np.ndarray
    d_dot: np.ndarray | None = None
    drift: np.ndarray | None = None


class Collision:
    """The collision pairs of an arm (self-collision and world obstacles) and their distances.

    Parameters
    ----------
    robot : the arm; its ``model`` places the geometry.
    obstacles : world obstacles (:class:`~stack.collision.obstacles.Obstacle`).
    margin : the safety margin d_s [m] a run is measured against (``metrics.collision``).
    self_collision : check the arm against itself (the pairs of :func:`self_pairs`).
    hulls : the meshes' convex hulls (default) or the meshes themselves (slow, unsigned).

    Raises InvalidArgument when the arm has no collision geometry, or an obstacle overlaps a
    geometry fixed to the world (the arm's base).
    """

    def __init__(self, robot: Robot, obstacles: list[Obstacle] | tuple = (), *,
                 margin: float = DEFAULT_MARGIN, self_collision: bool = True,
                 hulls: bool = True):
        if not (np.isfinite(margin) and margin >= 0):
            raise InvalidArgument(f"--safety-margin must be a distance ≥ 0 [m], got {margin}")
        geom = arm_geometry(robot, hulls)
        n_arm = geom.ngeoms
        if n_arm == 0:
            raise InvalidArgument(
                f"arm {robot.name!r} has no collision geometry (no <collision> element in its "
                "URDF): obstacles, a scene, a safety margin and self-collision need one")
        self.robot, self.model, self.margin, self.hulls = robot, robot.model, float(margin), hulls
        arm = range(n_arm)
        pairs, self.rule = self_pairs(robot, geom, arm) if self_collision else ([], "off")
        moving = [i for i in arm if geom.geometryObjects[i].parentJoint != 0]
        fixed = [i for i in arm if geom.geometryObjects[i].parentJoint == 0]
        self.obstacles = list(obstacles)
        for ob in self.obstacles:
            j = geom.addGeometryObject(pin.GeometryObject(ob.name, 0, 0, ob.placement,
                                                          ob.geometry()))
            pairs += [(i, j) for i in moving]
            self._refuse_overlap(geom, fixed, j)
        self.geom = geom
        for i, j in pairs:
            geom.addCollisionPair(pin.CollisionPair(i, j))
        self.pairs = pairs
        objs = geom.geometryObjects
        self.names = [(objs[i].name, objs[j].name) for i, j in pairs]
        self.joints = [(objs[i].parentJoint, objs[j].parentJoint) for i, j in pairs]
        self.bounds = SphereBounds(geom, pairs)
        joint_array = np.array(self.joints, dtype=int).reshape(-1, 2)
        support = support_mask(self.model)
        self._masks = support[joint_array.T]  # (2, n_pairs, nv): a's, b's
        self._all = np.arange(len(pairs))
        self.kernel = _rows_kernel(self, support)
        self._fresh()

    def _fresh(self) -> None:
        self.data = self.model.createData()
        self.gdata = pin.GeometryData(self.geom)
        for request in self.gdata.distanceRequests:
            request.gjk_tolerance = GJK_TOLERANCE
            request.epa_tolerance = GJK_TOLERANCE
        # the results' Python wrappers, made once (each refers to its element in gdata): reading
        # through them costs ~0.15 µs a pair, against ~0.7 µs through gdata.distanceResults
        self._results = list(self.gdata.distanceResults)
        self._placements = [self.data.oMi[j] for j in self.bounds.joints]  # likewise

    def _refuse_overlap(self, geom, fixed, j) -> None:
        """An obstacle overlapping the world-fixed geometry (the base) is refused."""
        if not fixed:
            return
        probe = pin.GeometryModel()
        for obj in geom.geometryObjects:
            probe.addGeometryObject(obj)
        for i in fixed:
            probe.addCollisionPair(pin.CollisionPair(i, j))
        gdata = pin.GeometryData(probe)
        data = self.model.createData()
        pin.computeDistances(self.model, data, probe, gdata, self.robot.home)
        for i, r in zip(fixed, gdata.distanceResults):
            if r.min_distance < 0:
                raise InvalidArgument(
                    f"obstacle {geom.geometryObjects[j].name!r} overlaps the arm's base "
                    f"{geom.geometryObjects[i].name!r} (by {-r.min_distance * 1e3:.3g} mm): "
                    "move it clear of the base")

    def copy(self) -> Collision:
        """The same pairs with their own work data (a controller's, beside the plant's)."""
        other = object.__new__(Collision)
        other.__dict__.update(self.__dict__)
        other._fresh()
        return other

    def detached(self) -> Collision:
        """A copy with its own geometry model too: moving its obstacles (a replay of a run's
        obstacle motion) moves nobody else's."""
        other = self.copy()
        other.geom, other.obstacles = self.geom.copy(), list(self.obstacles)
        other.bounds = SphereBounds(other.geom, other.pairs)  # (its obstacles' centres its own)
        other._fresh()
        return other

    def move_obstacle(self, index: int, position) -> None:
        """Put obstacle ``index`` (of ``obstacles``) at ``position`` [m, world], its
        orientation kept. Its placement is held in one place, the geometry model, which the
        law's :meth:`copy` shares: the plant's report and the law's rows both use the new
        position from their next distances. Raises InvalidArgument (and leaves it where it
        was) when it would overlap the arm's base, or ``position`` is not 3 finite numbers."""
        p = np.asarray(position, dtype=float).reshape(-1)
        ob = self.obstacles[index]
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InvalidArgument(f"obstacle {ob.name!r}: a position is 3 finite numbers [m], "
                                  f"got {np.asarray(position).tolist()}")
        j = self.geom.getGeometryId(ob.name)
        obj = self.geom.geometryObjects[j]
        before = obj.placement.copy()
        obj.placement = pin.SE3(before.rotation, p)
        n_arm = self.geom.ngeoms - len(self.obstacles)
        fixed = [i for i in range(n_arm) if self.geom.geometryObjects[i].parentJoint == 0]
        try:
            self._refuse_overlap(self.geom, fixed, j)
        except InvalidArgument:
            obj.placement = before
            raise
        self.bounds.update(self.geom)  # (shared with the copies, as the geometry model is)
        self.obstacles[index] = replace(ob, position=tuple(float(x) for x in p))

    def obstacle_positions(self) -> np.ndarray:
        """Every obstacle's centre where the geometry model holds it now, (n, 3) [m, world]."""
        objs = self.geom.geometryObjects
        return np.array([objs[self.geom.getGeometryId(o.name)].placement.translation
                         for o in self.obstacles]).reshape(-1, 3)

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    # ------------------------------------------------------------------ distances
    def distances(self, q: np.ndarray) -> np.ndarray:
        """The signed distance of every pair at q [m], all computed (also leaves the witness
        points in ``gdata`` and the kinematics in ``data``)."""
        pin.computeDistances(self.model, self.data, self.geom, self.gdata, q)
        return np.array([r.min_distance for r in self._results])

    def _place(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Forward kinematics at q, the joints' Jacobians (with v their rate too) and the
        geometries' placements, in ``data`` and ``gdata``."""
        if v is None:
            pin.computeJointJacobians(self.model, self.data, q)
        else:
            pin.computeJointJacobiansTimeVariation(self.model, self.data, q, v)
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata)

    def closest(self, q: np.ndarray) -> tuple[float, int, np.ndarray, np.ndarray]:
        """(d_min [m], its pair's index, witness point on a, on b [m]) at q; (inf, -1, NaN,
        NaN) without pairs. The exact minimum over the pairs, the lowest index among equals:
        the pairs computed in order of their lower bounds until the next bound exceeds the
        smallest distance found."""
        if not self.pairs:
            return np.inf, -1, np.full(3, np.nan), np.full(3, np.nan)
        if self.n_pairs < BROAD_PHASE_PAIRS:
            d = self.distances(q)
            k = int(np.argmin(d))
            r = self._results[k]
            return float(d[k]), k, r.getNearestPoint1().copy(), r.getNearestPoint2().copy()
        self._place(q)
        bound = self.bounds.lower_bounds(self._placements)
        order = np.argsort(bound)
        geom, gdata = self.geom, self.gdata
        best, k_best = np.inf, -1
        for k, lower in zip(order.tolist(), bound[order].tolist()):
            if lower > best:
                break
            d = pin.computeDistance(geom, gdata, k).min_distance
            if d < best or (d == best and k < k_best):
                best, k_best = d, k
        r = self._results[k_best]
        return float(best), k_best, r.getNearestPoint1().copy(), r.getNearestPoint2().copy()

    def witnesses(self, index) -> tuple[np.ndarray, np.ndarray]:
        """The witness points on a and on b [m] ((m, 3) each) of the pairs ``index``, at the
        q of the last :meth:`distances` (or :meth:`rows`) call that computed them."""
        results = [self._results[k] for k in np.asarray(index, dtype=int).tolist()]
        return (np.array([r.getNearestPoint1() for r in results]).reshape(-1, 3),
                np.array([r.getNearestPoint2() for r in results]).reshape(-1, 3))

    def rows(self, q: np.ndarray, influence: float, v: np.ndarray | None = None) -> Rows:
        """(d, n, J_d) of the pairs whose distance at q is below ``influence`` [m] (only the
        pairs whose lower bound is below it computed); given v [rad/s], ḋ and J̇_d v too. In
        one C++ call where the kernels have it (``kernel``, kernels/collision.cpp: the same
        arithmetic, held to this body by tests/test_kernels.py)."""
        if self.kernel is not None and self.pairs:
            out = self.kernel.rows(self.data, self.geom, self.gdata, q, v, float(influence))
            return Rows(np.array(out[0], dtype=int), *out[1:])
        if self.pairs:
            self._place(q, v)
            candidates = (self._all if influence == np.inf or self.n_pairs < BROAD_PHASE_PAIRS
                          else np.flatnonzero(
                              self.bounds.lower_bounds(self._placements) < influence))
            geom, gdata, near, d = self.geom, self.gdata, [], []
            for k in candidates.tolist():
                distance = pin.computeDistance(geom, gdata, k).min_distance
                if distance < influence:
                    near.append(k)
                    d.append(distance)
        if not self.pairs or not near:
            none = None if v is None else np.zeros(0)
            return Rows(np.zeros(0, dtype=int), np.zeros(0), np.zeros((0, 3)),
                        np.zeros((0, self.model.nv)), none, none)
        results = [self._results[k] for k in near]
        near, d = np.array(near), np.array(d)
        ends = np.array([[r.getNearestPoint1() for r in results],
                         [r.getNearestPoint2() for r in results]])  # (2, m, 3): on a, on b
        n = np.array([r.normal for r in results])
        if not self.hulls:  # coal leaves a mesh pair's normal unset: p_b − p_a = d n
            apart = d > 1e-12
            n[apart] = (ends[1] - ends[0])[apart] / d[apart, None]
        W = witness_wrenches(ends, n)
        mask = self._masks[:, near]
        sides = (W @ self.data.J) * mask  # (2, m, nv): n · J_x(p_x) of a, of b
        if v is None:
            return Rows(near, d, n, sides[1] - sides[0])
        d_dot, drift = self._rates(W, mask, ends, n, v)
        return Rows(near, d, n, sides[1] - sides[0], d_dot, drift)

    def _rates(self, W, mask, ends, n, v) -> tuple[np.ndarray, np.ndarray]:
        """(ḋ [m/s], J̇_d v [m/s²]) from ``data.J``, ``data.dJ`` at (q, v) (the module
        docstring); ``mask`` (2, m, nv) the sides' supports."""
        K = np.concatenate((self.data.J, self.data.dJ)) * v  # (12, nv): columns × their rate
        VA = mask @ K.T  # (2, m, 12): v_o, ω, a_o, α of each side's body
        omega = VA[..., 3:6]
        p_dot = VA[..., :3] + _cross(omega, ends)
        # W · (v_o, ω) = n · ṗ and W · (a_o, α) = n · a_o + α · (p × n), per side
        dots = np.einsum("smi,smki->ksm", W, VA.reshape(VA.shape[:2] + (2, 6)))
        acc = dots[1] + np.einsum("smi,smi->sm", omega, _cross(p_dot, n))  # + ω · (ṗ × n)
        return dots[0, 1] - dots[0, 0], acc[1] - acc[0]

    def drift(self, q: np.ndarray, v: np.ndarray, index, n: np.ndarray) -> np.ndarray:
        """J̇_d v [m/s²] of the pairs ``index`` (normals ``n``) at (q, v), from the witness
        points of the last distances computed, at this q (:meth:`rows` gives it with v)."""
        index = np.asarray(index, dtype=int)
        if not len(index):
            return np.zeros(0)
        self._place(q, v)
        ends = np.array(self.witnesses(index))
        return self._rates(witness_wrenches(ends, n), self._masks[:, index], ends, n, v)[1]

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(d, J_d) of every pair at q: ḋ = J_d v [m/s]."""
        rows = self.rows(q, np.inf)
        return rows.d, rows.J

    # ------------------------------------------------------------------ record
    def record(self, Q: np.ndarray) -> dict[str, np.ndarray]:
        """Per row of Q: ``d_min`` [m], ``d_min_pair`` (its pair's index, -1 without pairs)
        and ``d_witness`` (K, 6): the witness points on a and b [m]."""
        K = len(Q)
        d_min, pair, witness = np.full(K, np.inf), np.full(K, -1), np.full((K, 6), np.nan)
        for i, q in enumerate(Q):
            if not np.all(np.isfinite(q)):
                d_min[i] = np.nan
                continue
            d, k, pa, pb = self.closest(q)
            d_min[i], pair[i] = d, k
            witness[i, :3], witness[i, 3:] = pa, pb
        return {"d_min": d_min, "d_min_pair": pair, "d_witness": witness}

    def start_check(self, q0: np.ndarray) -> None:
        """A start already in collision (a pair overlapping at q0) is refused."""
        if not self.pairs:
            return
        d = self.distances(q0)
        k = int(np.argmin(d))
        if d[k] < 0:
            a, b = self.names[k]
            raise InvalidArgument(
                f"the start q0 is in collision: {a!r} and {b!r} overlap by "
                f"{-d[k] * 1e3:.3g} mm; give a --q0 clear of them or move the obstacle")

    def settings(self) -> dict:
        """summary.json's settings.collision."""
        return {"margin": self.margin, "geometry": "convex hulls" if self.hulls else "meshes",
                "pairs": self.n_pairs, "self_pairs": self.rule,
                "obstacles": [o.as_dict() for o in self.obstacles],
                "pair_names": [list(p) for p in self.names]}  # log's d_min_pair indexes these


def _rows_kernel(collision: Collision, support: np.ndarray):
    """The compiled :meth:`Collision.rows` of these pairs (kernels/collision.cpp), or None
    where the kernels are not built, not loaded, or older than it (the Python body runs)."""
    from stack.controllers import kernels

    make = getattr(kernels.EXTENSION, "CollisionRows", None)
    if make is None or not collision.pairs:
        return None
    b = collision.bounds
    return make(collision.model, {
        "pairs": np.array(collision.pairs, dtype=float), "centres": b.shape_centres,
        "radii": b.radius, "support": support, "hulls": bool(collision.hulls),
        "broad_phase": collision.n_pairs >= BROAD_PHASE_PAIRS})


def collision_of(robot: Robot, scenario) -> Collision | None:
    """A run's collision pairs: the arm against itself and the world's obstacles (the
    scenario's ``obstacles``, ``--obstacle`` values, and ``scene`` file), when any of them, a
    ``safety_margin`` [m] or ``self_collision`` is given; else None (no distances checked)."""
    s = scenario
    if not (s.obstacles or s.scene or s.self_collision or s.safety_margin is not None):
        return None
    return Collision(robot, obstacles_of(s.obstacles, s.scene),
                     margin=DEFAULT_MARGIN if s.safety_margin is None else float(s.safety_margin))
