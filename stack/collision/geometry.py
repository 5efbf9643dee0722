"""The arm's collision model: its URDF's ``<collision>`` elements, their convex hulls, and the
self-collision pairs.

Geometry
    Built by Pinocchio from the URDF's ``<collision>`` elements, meshes resolved by the same
    confined rule as the visuals (:func:`stack.model.urdf_meshes.confined_xml`), primitives
    (box, cylinder, sphere) as coal shapes, then reduced with the arm's locked joints (a locked
    link's geometry rides on its parent). Each mesh is replaced by its convex hull (coal's
    ``buildConvexHull``, qhull): a hull contains its mesh, so a distance to it is never larger
    than the mesh's (conservative), and convex pairs cost microseconds (GJK/EPA: a signed
    distance, negative = penetration depth) where the meshes' trees cost milliseconds.

Self-collision pairs (:func:`self_pairs`)
    Every pair of geometries on different joints, less the pairs on adjacent joints (one the
    parent of the other) and the pairs an SRDF disables, where example-robot-data ships one for
    the arm's URDF (``<description>/srdf/<stem>.srdf``, ``_robot`` dropped from the stem: Panda,
    UR5, xArm7); else less the pairs in contact at the home pose. Pairs of geometries fixed to
    the world (the base) never move relative to each other and are never kept.
"""

from __future__ import annotations

from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from stack.errors import RobotLoadError
from stack.model import catalogue
from stack.model.robot import Robot
from stack.model.urdf_meshes import confined_xml

HULL_OPTIONS = "Qt"  # qhull's options for buildConvexHull: triangulated facets


def arm_geometry(robot: Robot, hulls: bool = True) -> pin.GeometryModel:
    """The arm's collision geometry on ``robot.model`` (locked joints reduced); each mesh as
    its convex hull when ``hulls``, else as its mesh (coal's bounding-volume tree).

    Raises RobotLoadError when a collision mesh cannot be built."""
    xml = confined_xml(robot.urdf_xml, robot.urdf_path.parent, robot.package_dirs)
    full = robot._full_model
    try:
        geom = pin.buildGeomFromUrdfString(full, xml, pin.GeometryType.COLLISION,
                                           package_dirs=[])
    except (RuntimeError, ValueError) as exc:
        raise RobotLoadError(f"the collision geometry of {str(robot.urdf_path)!r} cannot be "
                             f"built: {' '.join(str(exc).split())[:200]}") from None
    if robot._locked_joint_ids:
        _, geom = pin.buildReducedModel(full, geom, robot._locked_joint_ids, robot._q_locked)
    if hulls:
        for obj in geom.geometryObjects:
            obj.geometry = hull_of(obj.geometry)
    return geom


def hull_of(shape):
    """The convex hull (coal.Convex) of a mesh; any other shape unchanged."""
    if not isinstance(shape, coal.BVHModelBase):
        return shape
    shape.buildConvexHull(True, HULL_OPTIONS)
    return shape.convex


def srdf_path(robot: Robot) -> Path | None:
    """The SRDF example-robot-data ships for this arm's URDF, or None."""
    try:
        share = catalogue.erd_share_dir()
    except RobotLoadError:
        return None
    path = robot.urdf_path.resolve()
    if not path.is_relative_to(share.resolve()):
        return None
    folder = path.parent.parent / "srdf"
    for stem in (path.stem, path.stem.removesuffix("_robot")):
        if (folder / f"{stem}.srdf").is_file():
            return folder / f"{stem}.srdf"
    return None


def moving_pairs(model: pin.Model, geom: pin.GeometryModel, arm: range) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j, of the arm's geometries ``arm`` that move relative to each other:
    on different joints, neither joint the other's parent."""
    objs = geom.geometryObjects
    out = []
    for i in arm:
        for j in arm:
            if j <= i:
                continue
            a, b = objs[i].parentJoint, objs[j].parentJoint
            if a == b or model.parents[a] == b or model.parents[b] == a:
                continue
            out.append((i, j))
    return out


def self_pairs(robot: Robot, geom: pin.GeometryModel, arm: range,
               ) -> tuple[list[tuple[int, int]], str]:
    """The self-collision pairs of the arm's geometries ``arm`` (indices into ``geom``) and the
    rule that chose them (the module docstring)."""
    pairs = moving_pairs(robot.model, geom, arm)
    srdf = srdf_path(robot)
    if srdf is not None:
        probe = pin.GeometryModel()
        for obj in geom.geometryObjects:
            probe.addGeometryObject(obj)
        for i, j in pairs:
            probe.addCollisionPair(pin.CollisionPair(i, j))
        pin.removeCollisionPairs(robot.model, probe, str(srdf))
        kept = {(cp.first, cp.second) for cp in probe.collisionPairs}
        pairs = [p for p in pairs if p in kept or p[::-1] in kept]
        return pairs, f"non-adjacent pairs less those disabled by {srdf.name}"
    if not pairs:
        return [], "no two geometries move relative to each other"
    touching = set(touching_pairs(robot.model, geom, pairs, robot.home))
    return ([p for p in pairs if p not in touching],
            f"non-adjacent pairs less {len(touching)} in contact at the home pose")


def touching_pairs(model: pin.Model, geom: pin.GeometryModel, pairs, q: np.ndarray
                   ) -> list[tuple[int, int]]:
    """The pairs whose signed distance at ``q`` is ≤ 0 (in contact or overlapping)."""
    data, gdata = model.createData(), None
    probe = pin.GeometryModel()
    for obj in geom.geometryObjects:
        probe.addGeometryObject(obj)
    for i, j in pairs:
        probe.addCollisionPair(pin.CollisionPair(i, j))
    gdata = pin.GeometryData(probe)
    pin.computeDistances(model, data, probe, gdata, q)
    return [p for p, r in zip(pairs, gdata.distanceResults) if r.min_distance <= 0.0]
