"""The mpc law's collision constraints: the pairs' signed distances as a crocoddyl residual.

With ``--mpc-solver csqp`` and a run's collision pairs (``--obstacle``, ``--scene``,
``--self-collision``), every knot but the first gets, for each constrained pair, the CSQP
inequality d_k(q) ≥ d_s (the run's safety margin [m]), as colmpc's
``ResidualDistanceCollision`` poses it (Haffemayer et al., 2024). colmpc's wheel is built for
Pinocchio 4.1 and fails on the 4.0 that crocoddyl's wheels need (a ``MemoryError`` at its
constructor), so the residual is written here: coal's distances (Pinocchio's
``computeDistances`` on the pairs' own geometry model) and Pinocchio's joint Jacobians,
evaluated in Python, one call a knot for all its pairs.

Residual r = (d_k), one row per constrained pair k of geometries a, b (each on its joint's
body, or fixed in the world): coal's signed distance of the two shapes at the knot's
placements (the arm's meshes as their convex hulls, :mod:`stack.collision.geometry`), and
its derivative in q,

    ∂d/∂q = n · (J_b(p_b) − J_a(p_a)) = (W_b · J) ∘ mask_b − (W_a · J) ∘ mask_a,

n the unit normal from a to b, p the witness points, W = [n; p × n], J Pinocchio's world-frame
joint Jacobian and mask a side's support (zero for the world), as
:meth:`stack.collision.distance.Collision.rows` has it (:func:`~stack.collision.distance.
witness_wrenches`; here one row at a time, :func:`~stack.collision.distance.witness_wrench`).
The kinematics are the knot's own: the differential model's ``calc`` has placed the joints
(``data.shared.pinocchio.oMi``) and its ``calcDiff`` has their Jacobian (``data.J``).

Which pairs (:func:`constrained_pairs`): each knot evaluates every constrained pair in
Python, so only the pairs that come within :data:`SELECT` [m] of the margin somewhere on the
reference's joint path (its IK) are constrained; the plant still reports every pair, and the
limit filter's collision rows (the QP laws' ones) keep every pair at each control step.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.collision.distance import support_mask, witness_wrench
from stack.controllers.avoidance import INFLUENCE

SELECT = 0.1  # [m]: a pair is constrained where the reference's path brings it this near
FAR = INFLUENCE  # [m]: beyond the margin + this, a constrained pair's row of R_x is left
# zero: the QP laws' influence distance, within which a pair gets its row at a control step
# (0.1 m computed 3-5 rows a knot on obstacle-panda-circle for the same path, and its solves
# took 1.5x as long: 3.2 against 2.2 ms, medians over the run)
GJK_TOLERANCE = 1e-9  # [m]: coal's GJK/EPA tolerance for the constraint's distance


def constrained_pairs(collision, q_rows: np.ndarray, margin: float) -> list[int]:
    """The indices of ``collision``'s pairs whose distance along the joint rows ``q_rows``
    (n, nq) comes below ``margin`` + :data:`SELECT` [m] (sorted)."""
    near = np.zeros(collision.n_pairs, dtype=bool)
    for q in np.atleast_2d(q_rows):
        near |= collision.distances(q) < margin + SELECT
    return np.flatnonzero(near).tolist()


def residual_class():
    """:class:`ResidualPairDistances`' class, made on first use (crocoddyl is imported only
    after the install check, :func:`stack.model.optimal_control.require_crocoddyl`)."""
    global _CLASSES
    if _CLASSES is None:
        _CLASSES = _make_classes()
    return _CLASSES[0]


_CLASSES = None


def _make_classes():
    import crocoddyl

    class ResidualPairDistances(crocoddyl.ResidualModelAbstract):
        """r_k = d_k(q) [m], one row per pair (a, b) of ``geom``'s objects in ``pairs``
        (see the module docstring): one residual for all of a knot's pairs, so that a knot
        costs one call into Python and one Jacobian per joint however many pairs share it.
        A pair farther than ``far`` [m] has a zero row in R_x: its constraint is far from
        active, and a step of the plan cannot close that much (one iteration moves the arm by
        millimetres); its distance is still exact in r, so the next knot evaluation sees it
        come nearer."""

        def __init__(self, state, nu: int, geom, pairs, far: float = np.inf):
            crocoddyl.ResidualModelAbstract.__init__(self, state, len(pairs), nu, True, False,
                                                     False)
            objects = geom.geometryObjects
            self.pairs = [(int(a), int(b)) for a, b in pairs]
            used = sorted({g for pair in self.pairs for g in pair})
            slot = {g: i for i, g in enumerate(used)}
            # the pairs' own geometry model: one placement update and one distance call a knot
            self.geom = pin.GeometryModel()
            for g in used:
                self.geom.addGeometryObject(objects[g])
            for a, b in self.pairs:
                self.geom.addCollisionPair(pin.CollisionPair(slot[a], slot[b]))
            joint = [objects[g].parentJoint for g in used]
            # the world-fixed geometries (obstacles): their placements follow ``geom``'s
            # (an --interactive slider moves them there) at each :meth:`refresh`
            self.source = geom
            self.fixed = [(slot[g], g) for g in used if objects[g].parentJoint == 0]
            self.pair_joints = np.array([(joint[slot[a]], joint[slot[b]]) for a, b in self.pairs],
                                        dtype=int).reshape(-1, 2)
            self.pin_model = state.pinocchio
            self.masks = support_mask(self.pin_model)[self.pair_joints.T]  # (2, m, nv)
            self.moving = self.pair_joints > 0  # (m, 2): the sides on a body (not the world)
            self.nv = self.pin_model.nv
            self.far = float(far)

        def refresh(self) -> None:
            """The obstacles' placements taken again from the run's geometry model."""
            mine, theirs = self.geom.geometryObjects, self.source.geometryObjects
            for slot, g in self.fixed:
                mine[slot].placement = theirs[g].placement

        def calc(self, data, x, u=None):
            pin.updateGeometryPlacements(self.pin_model, data.shared.pinocchio, self.geom,
                                         data.gdata)
            pin.computeDistances(self.geom, data.gdata)
            data.r[:] = [res.min_distance for res in data.results]

        def calcDiff(self, data, x, u=None):
            rows, r = data.rows, data.r
            rows[:] = 0.0
            J = data.shared.pinocchio.J  # the knot's world-frame joint Jacobian (6, nv)
            for k in np.flatnonzero(np.asarray(r) < self.far).tolist():
                res = data.results[k]
                # n · J_x(p) = W(p) · J on each moving side's support, p its witness point
                for side, sign in ((1, 1.0), (0, -1.0)):  # b, then a
                    if self.moving[k, side]:
                        p = res.getNearestPoint2() if side else res.getNearestPoint1()
                        w = witness_wrench(p, res.normal)
                        rows[k] += sign * (w @ J) * self.masks[side, k]
            if len(rows) == 1:  # (eigenpy gives a one-row matrix as a vector)
                data.Rx[: self.nv] = rows[0]
            else:
                data.Rx[:, : self.nv] = rows

        def createData(self, collector):
            return ResidualDataPairDistances(self, collector)

    class ResidualDataPairDistances(crocoddyl.ResidualDataAbstract):
        """The residual's data: coal's results (witness points, normals) from calc, for
        calcDiff, and the joints' Jacobians."""

        def __init__(self, model, collector):
            crocoddyl.ResidualDataAbstract.__init__(self, model, collector)
            self.gdata = pin.GeometryData(model.geom)
            for request in self.gdata.distanceRequests:
                request.enable_signed_distance = True
                request.gjk_tolerance = request.epa_tolerance = GJK_TOLERANCE
            self.results = list(self.gdata.distanceResults)  # wrappers made once
            self.rows = np.zeros((len(model.pairs), model.nv))

    return ResidualPairDistances, ResidualDataPairDistances
