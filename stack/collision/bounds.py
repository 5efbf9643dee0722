"""The broad phase of :class:`~stack.collision.distance.Collision`: a bounding sphere per
geometry, and from them a lower bound on every pair's signed distance, so that only the pairs
that can matter get coal's exact distance.

Each geometry x has a sphere of centre c_x (fixed in its body) and radius r_x [m] that contains
it: a convex hull's vertices about their box's centre, a sphere's or capsule's own, or else
coal's local bounding box (its corner radius). For a pair (a, b),

    d_ab ≥ |c_a − c_b| − r_a − r_b,

the distance of the two spheres. This holds for a signed distance too: moving the spheres
apart by their overlap separates the shapes inside them, so the shapes' penetration depth is at
most the spheres'. A pair whose bound is at or above a threshold (an influence distance, or
the smallest exact distance found so far) is not computed: its distance is at least the bound.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

PAD = 1e-9  # [m]: added to each radius, so coal's rounding cannot put a shape outside its sphere


def bounding_sphere(shape) -> tuple[np.ndarray, float]:
    """(centre [m], radius [m]) of a sphere containing ``shape``, in the shape's own frame."""
    if isinstance(shape, coal.ConvexBase):
        points = np.asarray(shape.points())
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        return centre, float(np.linalg.norm(points - centre, axis=1).max())
    if isinstance(shape, coal.Sphere):
        return np.zeros(3), float(shape.radius)
    if isinstance(shape, coal.Capsule):
        return np.zeros(3), float(shape.radius + shape.halfLength)
    shape.computeLocalAABB()
    return np.array(shape.aabb_center, dtype=float), float(shape.aabb_radius)


class SphereBounds:
    """The pairs' lower bounds from their geometries' bounding spheres (the module docstring).

    Parameters
    ----------
    geom : the collision model; each geometry's sphere is taken in its parent joint's frame.
    pairs : the pairs (i, j), indices into ``geom``.
    """

    def __init__(self, geom: pin.GeometryModel, pairs: list[tuple[int, int]]):
        self.pairs = list(pairs)
        self.update(geom)

    def update(self, geom: pin.GeometryModel) -> None:
        """(Re)take the geometries' spheres and the world-fixed ones' centres from ``geom``:
        after an obstacle moved (:meth:`~stack.collision.distance.Collision.move_obstacle`),
        whose centre the bounds hold."""
        pairs = self.pairs
        objs = geom.geometryObjects
        # the moving joints that carry a geometry; the world's (joint 0) never moves
        self.joints = sorted({int(o.parentJoint) for o in objs} - {0})
        slot = {j: k for k, j in enumerate(self.joints)}
        spheres = [bounding_sphere(obj.geometry) for obj in objs]
        centres = [obj.placement.act(c) for obj, (c, _) in zip(objs, spheres)]  # joint frame
        radius = np.array([r + PAD for _, r in spheres])
        # c_a − c_b of every pair, stacked (3 n_pairs,), is linear in the joints' placements:
        # = _gap @ h, h their homogeneous matrices (4 × 4 each) flattened, whose entries (3, 3)
        # are 1 and carry the world-fixed geometries' centres (_offset without a moving joint)
        self._gap = np.zeros((3 * len(pairs), 16 * len(self.joints)))
        self._offset = np.zeros(3 * len(pairs))
        for k, pair in enumerate(pairs):
            for g, sign in zip(pair, (1.0, -1.0)):
                joint = int(objs[g].parentJoint)
                if joint == 0:
                    self._offset[3 * k: 3 * k + 3] += sign * centres[g]
                    continue
                for i in range(3):
                    start = 16 * slot[joint] + 4 * i
                    self._gap[3 * k + i, start: start + 3] += sign * centres[g]
                    self._gap[3 * k + i, start + 3] += sign
        if self.joints:
            self._gap[:, 15] += self._offset
        self.reach = np.array([radius[a] + radius[b] for a, b in pairs])
        self.radius = radius
        # each sphere's centre in its shape's own frame (the compiled rows place them
        # through the geometry model's placements: kernels/collision.cpp)
        self.shape_centres = np.array([c for c, _ in spheres]).reshape(-1, 3)

    def lower_bounds(self, joint_placements: list) -> np.ndarray:
        """Every pair's lower bound [m] with the joints ``self.joints`` at
        ``joint_placements`` (their pin.SE3 in the world, e.g. wrappers of ``data.oMi``)."""
        if self.joints:
            h = np.concatenate([placement.homogeneous for placement in joint_placements])
            gap = (self._gap @ h.ravel()).reshape(-1, 3)
        else:
            gap = self._offset.reshape(-1, 3)
        return np.sqrt(np.einsum("pi,pi->p", gap, gap)) - self.reach
