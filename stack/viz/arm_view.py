"""An arm in a Meshcat scene: its visual geometry, configurations, paths, playback, animations.

:class:`ArmView` loads the arm's visual geometry (meshes or URDF primitives, through
``pinocchio.visualize.MeshcatVisualizer``) into a ``meshcat.Visualizer`` (live, from
:func:`stack.viz.window.connect`, or offline on :class:`stack.viz.html_page.OfflineWindow`)
and shows configurations, a desired path, the end effector's trace, real-time playback
(:meth:`ArmView.play`) and a browser-side animation (:meth:`ArmView.record_animation`, with
the frames of :func:`animation_frames`).

Coordinates
-----------
Scene paths: the arm's geometry ``g`` is the node ``/meshcat/<root>/visuals/<g.name>`` (root
``"arm"`` by default), the desired path ``/meshcat/<root>_desired_path``, the trace
``/meshcat/<root>_ee_trace``. Each geometry node's transform is Pinocchio's world placement
``oMg`` (``pin.updateGeometryPlacements``) times ``diag(meshScale, 1)``; the node's child
``<object>`` holds the mesh with its intrinsic transform (e.g. meshcat's y-axis cylinders
turned to Pinocchio's z axis). In the browser, three.js's world is y-up: meshcat's scene root is
rotated by Rx(-90°) (:data:`SCENE_ROOT_ROTATION`), so a node's ``matrixWorld`` is
``Rx(-pi/2) @ oMg @ diag(meshScale, 1)``. Lengths are in metres, times in seconds, angles in
radians.

Pinocchio's camera helpers call methods meshcat 0.3.2 lacks: use :meth:`ArmView.set_camera`.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pinocchio as pin

with warnings.catch_warnings():  # meshcat 0.3.2 imports zmq.eventloop.ioloop (deprecated)
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
    from meshcat.animation import Animation

from stack.errors import InvalidArgument, ViewerError
from stack.viz.confined import ConfinedVisualizer
from stack.viz.frames import SetAnimation, _check_points, _check_run, animation_frames
from stack.viz.server import MeshcatServer
from stack.viz.window import close_viewer, connect

__all__ = ["ArmView", "default_camera", "framing", "scene_scale"]

SCENE_ROOT_ROTATION = np.array(  # three.js world ← meshcat world: Rx(-pi/2)
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def _three(point) -> list[float]:
    """A world point (x, y, z) [m] in three.js's y-up frame: (x, z, −y)."""
    p = np.asarray(point, dtype=float).reshape(3)
    return [float(p[0]), float(p[2]), float(-p[1])]


# ===================================================================== the arm
VIEW_DIRECTION = np.array([0.8, -1.7, 0.8]) / np.linalg.norm([0.8, -1.7, 0.8])  # from −y
FOV = 75.0  # meshcat's camera: vertical field of view [deg]
FRAME_CONTROL = "frame the arm"  # the panel button that frames the view again


def arm_points(robot, q=None) -> np.ndarray:
    """World points that outline the arm at ``q`` (default home) [m]: every joint origin and
    the end-effector frame."""
    model, data = robot.model, robot.model.createData()
    q = robot.home if q is None else q
    pin.forwardKinematics(model, data, q)
    fid = robot.ee_frame_id
    points = [data.oMi[j].translation for j in range(model.njoints)]
    points.append(pin.updateFramePlacement(model, data, fid).translation)
    return np.array(points)


def scene_scale(robot) -> float:
    """The arm's size [m]: the largest distance between two points of :func:`arm_points`
    (at least 0.1 m); markers and path widths are drawn in proportion to it."""
    p = arm_points(robot)
    return max(0.1, float(np.max(np.linalg.norm(p[:, None] - p[None], axis=2))))


def framing(robot, points=None) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, the point it looks at) [m, world] that frame the arm and ``points``.

    The target is the centre of the bounding box of the arm at home (:func:`arm_points`),
    padded by a tenth of its size for the links' thickness, and of ``points`` (a path, K × 3);
    the camera looks at it from −y and above (:data:`VIEW_DIRECTION`), at the distance where
    the bounding sphere fills the vertical field of view (:data:`FOV`).
    """
    p = arm_points(robot)
    if points is not None and len(points):
        p = np.vstack([p, np.asarray(points, dtype=float)])
    lo, hi = p.min(axis=0), p.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo)) + 0.1 * scene_scale(robot)
    distance = radius / np.sin(np.radians(FOV) / 2.0)
    return centre + distance * VIEW_DIRECTION, centre


def default_camera(robot) -> np.ndarray:
    """The camera position of :func:`framing` for the arm alone [m]."""
    return framing(robot)[0]


class _Marker:
    """A sphere at the scene path ``name``, moved by its transform."""

    def __init__(self, viewer, name: str, radius: float, color: int, opacity: float = 1.0):
        self.node = viewer[name]
        material = mg.MeshLambertMaterial(color=color, opacity=opacity,
                                          transparent=opacity < 1.0)
        self.node.set_object(mg.Sphere(radius), material)

    def place(self, position) -> None:
        T = np.eye(4)
        T[:3, 3] = position
        self.node.set_transform(T)


class ArmView:
    """An arm in a Meshcat scene: its visual geometry, a desired path and the end effector's trace.

    Parameters
    ----------
    robot : a :class:`stack.Robot`; its ``visual_model`` (meshes or URDF primitives) is loaded.
    viewer : a ``meshcat.Visualizer`` (from :func:`connect`, or on an :class:`OfflineWindow`),
        a :class:`MeshcatServer`, or a ZMQ URL.
    root : the scene node under ``/meshcat`` that holds the arm.
    color : an RGBA colour (0..1) for every geometry instead of the URDF's materials.
    camera : ``"auto"`` (:meth:`frame`: the camera looks at the arm from −y, at a distance
        for its size), a world position [m] (see :meth:`set_camera`), or None to leave
        meshcat's camera.

    Attributes
    ----------
    node_paths : geometry name → its full scene path (``/meshcat/<root>/visuals/<name>``).
    scale : the arm's size [m] (:func:`scene_scale`): paths and markers are drawn in
        proportion to it, so they show on a 2-link arm and a 7-DOF arm alike.
    """

    def __init__(self, robot, viewer, *, root: str = "arm", color=None, camera="auto"):
        if isinstance(viewer, MeshcatServer):
            viewer = viewer.visualizer()
        elif isinstance(viewer, str):
            viewer = connect(viewer)
        if not isinstance(viewer, meshcat.Visualizer):
            raise InvalidArgument(
                f"viewer must be a meshcat.Visualizer, MeshcatServer or ZMQ URL, got {viewer!r}"
            )
        if not root or "/" in root:
            raise InvalidArgument(f"root must be a non-empty name without '/', got {root!r}")
        self.robot = robot
        self.viewer = viewer
        self.root = root
        self.visual_model = robot.visual_model
        self._data = robot.model.createData()
        self._gdata = pin.GeometryData(self.visual_model)
        self._viz = ConfinedVisualizer(robot.model, None, self.visual_model,
                                       roots=robot.mesh_roots)
        self._viz.initViewer(viewer=viewer)
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            self._viz.loadViewerModel(rootNodeName=root, visual_color=color)
        for w in said:  # Pinocchio's are several lines: one each here
            warnings.warn(" ".join(str(w.message).split()), w.category, stacklevel=2)
        self._names = {
            g.name: self._viz.getViewerNodeName(g, pin.GeometryType.VISUAL)
            for g in self.visual_model.geometryObjects
        }
        self.node_paths = {n: viewer[rel].path.lower() for n, rel in self._names.items()}
        self._trace_points = np.zeros((0, 3))
        self.q = None
        self.display(robot.home)
        self.scale = scene_scale(robot)
        if isinstance(camera, str) and camera == "auto":
            self.frame()
        elif camera is not None:
            self.set_camera(camera)

    # ------------------------------------------------------------- kinematics
    def _place_geometry(self, q: np.ndarray) -> None:
        """Update ``self._gdata.oMg``, every geometry's world placement, at a checked ``q``."""
        pin.forwardKinematics(self.robot.model, self._data, q)
        pin.updateGeometryPlacements(self.robot.model, self._data, self.visual_model, self._gdata)

    def node_matrices(self, q) -> dict[str, np.ndarray]:
        """Each geometry node's 4×4 transform at ``q`` in meshcat's world (z up) [m]:
        ``oMg @ diag(meshScale, 1)``."""
        self._place_geometry(self.robot.check_q(q))
        out = {}
        for gid, g in enumerate(self.visual_model.geometryObjects):
            T = self._gdata.oMg[gid].homogeneous @ np.diag(np.append(g.meshScale, 1.0))
            out[g.name] = T
        return out

    def ee_positions(self, q) -> np.ndarray:
        """World positions of the end-effector frame for each row of ``q`` (K, nq) [m]."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        out = np.empty((q.shape[0], 3))
        fid = self.robot.ee_frame_id
        for k, qk in enumerate(q):
            pin.forwardKinematics(self.robot.model, self._data, self.robot.check_q(qk))
            out[k] = pin.updateFramePlacement(self.robot.model, self._data, fid).translation
        return out

    # ------------------------------------------------------------- scene
    def display(self, q) -> None:
        """Place every geometry at configuration ``q`` [rad]."""
        q = self.robot.check_q(q)
        self._viz.display(q)
        self.q = q

    def set_visible(self, visible: bool) -> None:
        """Show or hide the whole arm (the paths stay)."""
        self.viewer[self.root].set_property("visible", bool(visible))

    def hide(self) -> None:
        """Hide the arm."""
        self.set_visible(False)

    def show(self) -> None:
        """Show the arm."""
        self.set_visible(True)

    def _line(self, name: str, points: np.ndarray, color: int) -> None:
        """A polyline, and its points as dots a hundredth of the arm's size across (WebGL
        draws every line one pixel wide, too thin to see beside a large arm), in ``color``."""
        pts = points if len(points) > 1 else np.vstack([points, points])
        geometry = mg.PointsGeometry(np.ascontiguousarray(pts.T, dtype=np.float32))
        self.viewer[name].set_object(mg.Line(geometry, mg.LineBasicMaterial(color=color)))
        # meshcat's PointsMaterial always takes its colours from the vertices: give them
        rgb = np.array([(color >> 16) & 255, (color >> 8) & 255, color & 255]) / 255.0
        colored = mg.PointsGeometry(geometry.position, np.repeat(
            rgb[:, None], pts.shape[0], axis=1).astype(np.float32))
        dots = mg.PointsMaterial(size=0.01 * self.scale, color=color)
        self.viewer[f"{name}_dots"].set_object(mg.Points(colored, dots))

    def set_desired_path(self, points, color: int = 0x2CA02C) -> None:
        """Draw the desired end-effector path: a polyline through world points (K, 3) [m]."""
        self._line(f"{self.root}_desired_path", _check_points("points", points), color)

    def clear_desired_path(self) -> None:
        """Remove the desired path."""
        self.viewer[f"{self.root}_desired_path"].delete()
        self.viewer[f"{self.root}_desired_path_dots"].delete()

    def set_trace(self, points, color: int = 0xD62728, *, part: str = "") -> None:
        """Draw the end effector's actual trace: a polyline through world points (K, 3) [m].
        ``part`` names one piece of a trace drawn in several (``/meshcat/<root>_ee_trace<part>``:
        a live view resends only its recent piece)."""
        pts = _check_points("points", points)
        self._trace_points = pts
        self._line(f"{self.root}_ee_trace{part}", pts, color)

    def clear_trace(self) -> None:
        """Remove the trace."""
        self._trace_points = np.zeros((0, 3))
        self.viewer[f"{self.root}_ee_trace"].delete()
        self.viewer[f"{self.root}_ee_trace_dots"].delete()

    def marker(self, name: str, color: int, size: float = 0.03, opacity: float = 1.0
               ) -> _Marker:
        """A sphere of radius ``size`` × the arm's size at ``/meshcat/<root>_<name>``; move it
        with its ``place(position)`` [m]."""
        return _Marker(self.viewer, f"{self.root}_{name}", size * self.scale, color, opacity)

    def frame(self, points=None) -> None:
        """Point the camera at the arm and ``points`` (K × 3, e.g. its path) from a distance
        for their size (:func:`framing`), and put a "frame the arm" button in the page's panel
        that does it again.

        meshcat 0.3.2 orbits its camera about the world origin and offers no command to move
        that centre: the button's callback, which the page evaluates once when the control is
        added, sets the orbit centre and the camera position itself (three.js's y-up frame).
        A window without a panel (another server) only gets the camera position.
        """
        position, target = framing(self.robot, points)
        send_control = getattr(self.viewer.window, "send_control", None)
        if send_control is None:
            self.set_camera(position)
            return
        p, c = _three(position), _three(target)
        js = ("(() => { const frame = () => { "
              f"this.controls.target.set({c[0]!r}, {c[1]!r}, {c[2]!r}); "
              f"this.camera.position.set({p[0]!r}, {p[1]!r}, {p[2]!r}); "
              "this.controls.update(); this.set_dirty(); }; frame(); return frame; })()")
        send_control({"type": "set_control", "name": FRAME_CONTROL, "callback": js})

    def set_camera(self, position, *, zoom: float | None = None) -> None:
        """Put the default camera at a world position [m] (it keeps looking at the origin).

        meshcat 0.3.2's camera node is expressed in three.js's y-up frame, so the world point
        (x, y, z) is set as (x, z, -y).
        """
        cam = self.viewer["/Cameras/default/rotated/<object>"]
        cam.set_property("position", _three(position))
        if zoom is not None:
            cam.set_property("zoom", float(zoom))

    def wait_for_browser(self, timeout: float = 60.0, period: float = 0.1) -> bool:
        """Wait until a browser page is connected to the server, at most ``timeout`` [s].

        Returns True when one is, False on timeout. Unlike meshcat's ``Visualizer.wait``, the
        server stays responsive meanwhile. Needs a server from :func:`start_server`; raises
        ViewerError for an offline window or another server.
        """
        browsers = getattr(self.viewer.window, "browsers", None)
        if browsers is None:
            raise ViewerError("this viewer has no server that browsers could connect to")
        deadline = time.monotonic() + timeout
        while browsers() == 0:
            if time.monotonic() >= deadline:
                return False
            time.sleep(period)
        return True

    def close(self) -> None:
        """Close the viewer's connection (the server keeps the scene)."""
        close_viewer(self.viewer)

    # ------------------------------------------------------------- time
    def play(
        self,
        t,
        q,
        speed: float = 1.0,
        *,
        trace: bool = True,
        max_rate: float = 60.0,
        max_trace_points: int = 2000,
        progress=None,
        on_frame=None,
    ) -> float:
        """Show the run ``q(t)`` at ``speed`` × real time, sleeping to the wall clock.

        Samples that fall behind the clock are skipped (at most ``max_rate`` frames are sent
        per wall-clock second); the last sample is always shown.

        Parameters
        ----------
        t : (K,) run times [s]; q : (K, nq) configurations [rad].
        speed : playback speed, 1.0 = real time; 2.0 plays twice as fast.
        trace : also draw the end effector's trace up to the shown sample.
        max_rate : most frames sent per wall-clock second [Hz].
        max_trace_points : the trace is thinned to at most this many points.
        progress : called as ``progress(shown, total)`` [s of run time] about four times a
            wall-clock second and once at the end (None: nothing is told).
        on_frame : called as ``on_frame(i)`` after sample ``i`` is shown (e.g. to draw more).

        Returns
        -------
        The wall-clock time the playback took [s].
        """
        t, q = _check_run(self.robot, t, q)
        if not speed > 0 or not max_rate > 0:
            raise InvalidArgument(f"speed and max_rate must be positive, got {speed}, {max_rate}")
        run = t - t[0]
        ee = self.ee_positions(q) if trace else None
        start = time.monotonic()
        shown = -1
        last_sent = -np.inf
        last_told = -np.inf
        while True:
            now = time.monotonic()
            i = int(np.searchsorted(run, (now - start) * speed, side="right")) - 1
            i = min(max(i, 0), t.size - 1)
            if i > shown:
                self.display(q[i])
                if trace:
                    keep = np.linspace(0, i, min(i + 1, max(2, max_trace_points)))
                    self.set_trace(ee[np.unique(np.round(keep).astype(int))])
                if on_frame is not None:
                    on_frame(i)
                shown, last_sent = i, time.monotonic()
                if progress is not None and (last_sent - last_told >= 0.25 or i == t.size - 1):
                    progress(float(run[i]), float(run[-1]))
                    last_told = last_sent
            if shown >= t.size - 1:
                break
            due = start + run[shown + 1] / speed
            wake = max(due, last_sent + 1.0 / max_rate)
            delay = wake - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        return time.monotonic() - start

    def record_animation(
        self, t, q, fps: float = 30.0, *, play: bool = True, repetitions: int = 1,
        decorate=None,
    ) -> Animation:
        """Send the run to the browser as a ``meshcat.animation.Animation`` of the node transforms.

        The browser's "Animations" controls (play, pause, reset, time scrubber) then replay it
        without Python. One run-time second is one animation second; frames are those of
        :func:`animation_frames`. With ``repetitions == 1`` the clip plays once and stays on
        its last frame (three.js ``LoopOnce``, clamped).

        Parameters
        ----------
        t : (K,) run times [s]; q : (K, nq) configurations [rad].
        fps : animation frames per second [Hz].
        play : start playing as soon as it is loaded (with False, meshcat's time scrubber
            acts only once "play" was pressed).
        repetitions : how many times it plays.
        decorate : called as ``decorate(frame, k, time_k, q_k)`` in each frame, to key more
            nodes in the same clip (e.g. :meth:`stack.viz.obstacle_view.ObstacleView.key`).

        Returns
        -------
        The Animation (clips keyed by scene path; keyframe ``k`` at ``k / fps`` s).
        """
        if not isinstance(repetitions, (int, np.integer)) or repetitions < 1:
            raise InvalidArgument(f"repetitions must be a positive integer, got {repetitions!r}")
        times, qs = animation_frames(self.robot, t, q, fps)
        anim = Animation(default_framerate=fps)
        previous: dict[str, np.ndarray] = {}
        for k, qk in enumerate(qs):
            self._place_geometry(qk)
            with anim.at_frame(self.viewer, k) as frame:
                for gid, g in enumerate(self.visual_model.geometryObjects):
                    M = self._gdata.oMg[gid]
                    quat = pin.Quaternion(M.rotation).coeffs().copy()  # x, y, z, w
                    prev = previous.get(g.name)
                    if prev is not None and float(np.dot(prev, quat)) < 0:
                        quat = -quat  # keep the track continuous
                    previous[g.name] = quat
                    node = frame[self._names[g.name]]
                    node.set_property("position", "vector3", [float(x) for x in M.translation])
                    node.set_property("quaternion", "quaternion", [float(x) for x in quat])
                    if k in (0, len(qs) - 1) and not np.allclose(g.meshScale, 1.0):
                        node.set_property("scale", "vector3", [float(x) for x in g.meshScale])
                if decorate is not None:
                    decorate(frame, k, float(times[k]), qk)
        self.viewer.window.send(SetAnimation(anim, play, int(repetitions)))
        return anim

