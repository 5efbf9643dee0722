"""World obstacles and the closest pair's witness segment in a Meshcat scene.

:class:`ObstacleView` draws each obstacle of a run (:class:`~stack.collision.obstacles.Obstacle`)
as a translucent object, and the segment between the two witness points of the pair at minimum
distance (:meth:`stack.collision.distance.Collision.closest`). :func:`closest_frames` computes
that pair at each frame of an animation, with the obstacles where a log put them.

Coordinates
-----------
Scene paths: obstacle ``ob`` is the node ``/meshcat/obstacles/<ob.name>``; its transform is the
obstacle's placement in the world (``Obstacle.placement``, z up), and its object is drawn in
the obstacle's own frame, as coal defines the shape: a sphere (meshcat's), a box with its
sides along its axes (meshcat's, centred), a capsule along its z axis (Pinocchio's capsule
mesh, ``createCapsule``: meshcat has no capsule primitive, and its cylinders run along y). In
the browser the node's ``matrixWorld`` is ``Rx(-pi/2) @ placement`` (three.js's y-up root,
:data:`stack.viz.arm_view.SCENE_ROOT_ROTATION`).

The witness segment is two nodes, ``/meshcat/<root>_closest/clear`` (orange: d ≥ the safety
margin) and ``/meshcat/<root>_closest/below`` (red: d below it). Each holds a cylinder of height
1 along its y axis, centred: a transform (:func:`segment_matrix`) with its y column
p_b − p_a and its origin at their midpoint maps the cylinder's axis ends (0, ∓½, 0) onto the
witness points p_a, p_b [m, world]. The node not in use is shrunk to :data:`HIDDEN_SCALE`
(three.js's animation tracks key position, quaternion and scale). Lengths in metres.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin

with warnings.catch_warnings():  # meshcat 0.3.2 imports zmq.eventloop.ioloop (deprecated)
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat.geometry as mg
from pinocchio.visualize.meshcat_visualizer import createCapsule

__all__ = ["ObstacleView", "closest_frames", "draw_obstacles", "obstacle_geometry",
           "segment_matrix"]

OBSTACLE_COLOR = 0x4C72B0
OBSTACLE_OPACITY = 0.35
CLEAR_COLOR = 0xFF7F0E  # the segment while d ≥ the margin
BELOW_COLOR = 0xD62728  # and below it
SEGMENT_RADIUS = 0.004  # × the arm's size (the Panda's: 4.4 mm)
HIDDEN_SCALE = 1e-6  # the unused segment node's scale
_Y = np.array([0.0, 1.0, 0.0])


class _CapsuleGeometry(mg.TriangularMeshGeometry):
    """Pinocchio's capsule mesh (along z, centred) with its surface normals, which
    three.js's lighting needs and meshcat's triangle meshes do not send."""

    def __init__(self, radius: float, length: float):
        mesh = createCapsule(length, radius)
        super().__init__(mesh.vertices, mesh.faces)
        v = self.vertices.astype(float)
        axis = np.zeros_like(v)
        axis[:, 2] = np.clip(v[:, 2], -length / 2, length / 2)
        n = v - axis
        self.normals = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)

    def lower(self, object_data):
        out = super().lower(object_data)
        out["data"]["attributes"]["normal"] = mg.pack_numpy_array(self.normals.T)
        return out


def obstacle_geometry(obstacle) -> mg.Geometry:
    """The meshcat geometry of an obstacle, in its own frame (the module docstring)."""
    if obstacle.shape == "sphere":
        return mg.Sphere(obstacle.size[0])
    if obstacle.shape == "box":
        return mg.Box(list(obstacle.size))
    return _CapsuleGeometry(*obstacle.size)


def _rotation(pa: np.ndarray, pb: np.ndarray) -> tuple[np.ndarray, float]:
    """(the rotation that turns y onto p_b − p_a, |p_b − p_a| [m]); identity when they meet."""
    u = pb - pa
    length = float(np.linalg.norm(u))
    if length < 1e-12:
        return np.eye(3), length
    return pin.Quaternion.FromTwoVectors(_Y, u / length).toRotationMatrix(), length


def segment_matrix(pa, pb) -> np.ndarray:
    """The 4×4 transform [m] that maps the unit cylinder's axis ends (0, ∓½, 0) to p_a, p_b."""
    pa, pb = np.asarray(pa, dtype=float), np.asarray(pb, dtype=float)
    R, length = _rotation(pa, pb)
    T = np.eye(4)
    T[:3, :3] = R @ np.diag([1.0, length, 1.0])
    T[:3, 3] = 0.5 * (pa + pb)
    return T


def closest_frames(collision, times, qs, t_log=None, positions=None):
    """The closest pair at each frame: (d (N,) [m], p_a (N, 3), p_b (N, 3), obstacle
    positions (N, n, 3) [m]) at the configurations ``qs`` of the frame ``times`` [s].

    ``positions`` (K, 3 n), the obstacles' centres logged at the times ``t_log`` (an
    interactive run's ``obstacle_position`` columns), puts them, at each frame, where the
    last logged row at or before it had them; without it they stay where ``collision`` holds
    them. The distances are those of a :meth:`~stack.collision.distance.Collision.detached`
    copy: the run's collision model is left as it is."""
    own = collision.detached()
    n = len(own.obstacles)
    N = len(qs)
    d, pa, pb = np.empty(N), np.empty((N, 3)), np.empty((N, 3))
    where = np.empty((N, n, 3))
    for k, (tk, qk) in enumerate(zip(times, qs)):
        if positions is not None and n:
            i = max(0, int(np.searchsorted(t_log, tk + 1e-12, side="right")) - 1)
            row = np.asarray(positions[i], dtype=float).reshape(n, 3)
            for j in range(n):
                if not np.array_equal(row[j], own.obstacles[j].position):
                    own.move_obstacle(j, row[j])
        d[k], _, pa[k], pb[k] = own.closest(qk)
        where[k] = own.obstacle_positions()
    return d, pa, pb, where


class ObstacleView:
    """A run's obstacles and its closest pair's witness segment in a Meshcat scene.

    Parameters
    ----------
    viewer : the ``meshcat.Visualizer`` of an :class:`~stack.viz.arm_view.ArmView`.
    obstacles : the run's obstacles (``Collision.obstacles``), drawn where they are.
    margin : the safety margin [m]: the segment is red below it.
    scale : the arm's size [m] (``ArmView.scale``); the segment's radius is in proportion.
    root : the arm's scene node name (the segment is ``/meshcat/<root>_closest``).
    """

    def __init__(self, viewer, obstacles, margin: float, scale: float, root: str = "arm"):
        self.viewer, self.margin = viewer, float(margin)
        self.names = [o.name for o in obstacles]
        self.node_paths = {n: f"/meshcat/obstacles/{n}" for n in self.names}
        self.segment_paths = {k: f"/meshcat/{root}_closest/{k}" for k in ("clear", "below")}
        self._quat: np.ndarray | None = None  # the last keyed quaternion
        for ob in obstacles:
            material = mg.MeshLambertMaterial(color=OBSTACLE_COLOR, opacity=OBSTACLE_OPACITY,
                                              transparent=True)
            node = viewer[f"obstacles/{ob.name}"]
            node.set_object(obstacle_geometry(ob), material)
            node.set_transform(ob.placement.homogeneous)
        self._rotations = [ob.placement.rotation.copy() for ob in obstacles]
        cylinder = mg.Cylinder(1.0, SEGMENT_RADIUS * scale)
        for kind, color in (("clear", CLEAR_COLOR), ("below", BELOW_COLOR)):
            node = viewer[self._rel(self.segment_paths[kind])]
            node.set_object(cylinder, mg.MeshLambertMaterial(color=color))
            node.set_transform(np.diag([HIDDEN_SCALE] * 3 + [1.0]))

    @staticmethod
    def _rel(path: str) -> str:
        return path[len("/meshcat/"):]

    def place(self, positions) -> None:
        """Move the obstacles' nodes to ``positions`` (n, 3) [m, world], orientations kept."""
        for name, R, p in zip(self.names, self._rotations, np.reshape(positions, (-1, 3))):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, p
            self.viewer[f"obstacles/{name}"].set_transform(T)

    def segment_matrices(self, pa, pb, d: float) -> dict[str, np.ndarray]:
        """Each segment node's transform [m] for the witness points p_a, p_b at distance d."""
        shown = "below" if d < self.margin else "clear"
        T = segment_matrix(pa, pb)
        hidden = np.diag([HIDDEN_SCALE] * 3 + [1.0])
        hidden[:3, 3] = T[:3, 3]
        return {kind: T if kind == shown else hidden for kind in self.segment_paths}

    def show_closest(self, pa, pb, d: float) -> None:
        """Draw the segment from p_a to p_b [m], red when d [m] is below the margin; hidden
        when there is no pair (d infinite or NaN)."""
        if not np.isfinite(d):
            for path in self.segment_paths.values():
                self.viewer[self._rel(path)].set_transform(np.diag([HIDDEN_SCALE] * 3 + [1.0]))
            return
        for kind, T in self.segment_matrices(pa, pb, d).items():
            self.viewer[self._rel(self.segment_paths[kind])].set_transform(T)

    def key(self, frame, pa, pb, d: float, positions=None) -> None:
        """Key one animation frame (a ``meshcat.animation`` frame): the segment, and the
        obstacles at ``positions`` (n, 3) [m] when given."""
        if positions is not None:
            for name, p in zip(self.names, np.reshape(positions, (-1, 3))):
                frame[f"obstacles/{name}"].set_property("position", "vector3",
                                                        [float(x) for x in p])
        if not np.isfinite(d):
            return
        R, length = _rotation(np.asarray(pa, dtype=float), np.asarray(pb, dtype=float))
        mid = 0.5 * (np.asarray(pa, dtype=float) + np.asarray(pb, dtype=float))
        quat = pin.Quaternion(R).coeffs().copy()  # x, y, z, w
        if self._quat is not None and float(np.dot(self._quat, quat)) < 0:
            quat = -quat  # keep the track continuous
        self._quat = quat
        shown = "below" if d < self.margin else "clear"
        for kind, path in self.segment_paths.items():
            node = frame[self._rel(path)]
            scale = [1.0, length, 1.0] if kind == shown else [HIDDEN_SCALE] * 3
            node.set_property("position", "vector3", [float(x) for x in mid])
            node.set_property("quaternion", "quaternion", [float(x) for x in quat])
            node.set_property("scale", "vector3", [float(x) for x in scale])


def draw_obstacles(view, collision, t, q, fps: float = 30.0, positions=None):
    """A run's obstacles and witness segment in an :class:`~stack.viz.arm_view.ArmView`'s
    scene, shown at the run's first sample; returns (the :class:`ObstacleView`, the
    ``decorate`` of :meth:`~stack.viz.arm_view.ArmView.record_animation` that keys them at
    every frame of its animation at ``fps``). ``positions``: the obstacles' logged centres
    (:func:`closest_frames`)."""
    from stack.viz.frames import animation_frames

    shown = ObstacleView(view.viewer, collision.obstacles, collision.margin, view.scale,
                         view.root)
    times, qs = animation_frames(view.robot, t, q, fps)
    d, pa, pb, where = closest_frames(collision, times, qs, t, positions)
    moving = positions is not None
    if moving:
        shown.place(where[0])
    shown.show_closest(pa[0], pb[0], d[0])

    def decorate(frame, k, time_k, q_k):
        shown.key(frame, pa[k], pb[k], d[k], where[k] if moving else None)

    return shown, decorate
