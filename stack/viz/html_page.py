"""Self-contained HTML replays: a run's Meshcat scene in one file, with no server and no network.

:func:`write_html` builds the scene of :class:`stack.viz.arm_view.ArmView` on an
:class:`OfflineWindow` (a meshcat window with no server: it keeps the commands in memory, as
meshcat's server stores them) and writes one HTML page that inlines meshcat's viewer
(``main.min.js``), every mesh and the animation: it replays in any browser, offline. A
Content-Security-Policy forbids every remote load, and :func:`remote_urls` checks that the page
names none. Lengths are in metres, times in seconds, angles in radians.
"""

from __future__ import annotations

import base64
import html as html_lib
import json
import re
import warnings
from pathlib import Path

import numpy as np
import umsgpack

with warnings.catch_warnings():  # meshcat 0.3.2 imports zmq.eventloop.ioloop (deprecated)
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    from meshcat.servers.tree import SceneTree, find_node, walk

from stack.errors import ViewerError
from stack.output.atomic import write_text
from stack.viz.arm_view import ArmView
from stack.viz.frames import _check_run

__all__ = ["OfflineWindow", "remote_urls", "write_html"]

_VIEWER_JS = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
# XML namespace names that main.min.js compares against; they are identifiers, never loaded
_NAMESPACE_URLS = {"http://www.w3.org/1999/xhtml", "http://www.w3.org/2000/svg"}


class OfflineWindow:
    """A meshcat window with no server: it keeps the scene in memory and renders it as HTML.

    Pass it as ``meshcat.Visualizer(window=OfflineWindow())``; every ``set_object``,
    ``set_transform``, ``set_property``, ``set_animation`` and ``delete`` is stored exactly as
    meshcat's server stores it, and :meth:`static_html` returns the self-contained page.
    """

    web_url = None
    zmq_url = None
    server_proc = None

    def __init__(self):
        self.tree = SceneTree()
        self.controls: dict[str, bytes] = {}  # the panel's controls, by name

    def send_control(self, command: dict) -> None:
        """Keep a panel command (``set_control``: e.g. the "frame the arm" button, whose
        callback the page runs once as it loads)."""
        if command.get("type") == "set_control":
            self.controls[command["name"]] = umsgpack.packb(command)
        elif command.get("type") == "delete_control":
            self.controls.pop(command.get("name"), None)

    def send(self, command) -> None:
        data = command.lower()
        packed = umsgpack.packb(data)
        cmd = data["type"]
        path = [p for p in data["path"].split("/") if p]
        if cmd == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if cmd == "set_object":
            node.object, node.properties = packed, []
        elif cmd == "set_transform":
            node.transform = packed
        elif cmd == "set_property":
            node.properties.append(packed)
        elif cmd == "set_animation":
            node.animation = packed
        else:
            raise ViewerError(f"an offline window cannot run the command {cmd!r}")

    def commands(self) -> list[bytes]:
        """The scene as msgpack-encoded meshcat commands: objects, properties and transforms
        in tree order, then the animations, then the panel's controls."""
        scene, animations = [], []
        for node in walk(self.tree):
            if node.object is not None:
                scene.append(node.object)
            scene.extend(node.properties)
            if node.transform is not None:
                scene.append(node.transform)
            if node.animation is not None:
                animations.append(node.animation)
        return scene + animations + list(self.controls.values())

    def static_html(self, title: str = "MeshCat") -> str:
        """One HTML page that rebuilds the scene with meshcat's inlined viewer, offline."""
        return _static_html(self.commands(), title)

    get_scene = static_html

    def open(self):
        raise ViewerError("an offline window has no server to open; write its HTML instead")

    def wait(self):
        raise ViewerError("an offline window has no browser to wait for")

    def get_image(self):
        raise ViewerError("an offline window cannot capture an image: it renders nothing")

    def close(self) -> None:
        pass


_CSP = (
    "default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; style-src 'unsafe-inline'; "
    "img-src data: blob:; media-src data: blob:; font-src data:; connect-src data: blob:; "
    "worker-src blob:"
)

_HTML = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{csp}">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{viewer_js}
</script>
<script type="application/json" id="meshcat-commands">{commands}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var commands = JSON.parse(document.getElementById("meshcat-commands").textContent);
  for (var i = 0; i < commands.length; i++) {{
    var text = atob(commands[i]);
    var bytes = new Uint8Array(text.length);
    for (var j = 0; j < text.length; j++) bytes[j] = text.charCodeAt(j);
    viewer.handle_command_bytearray(bytes);
  }}
  window.meshcat_commands_loaded = commands.length;
}})();
</script>
</body>
</html>
"""


def _static_html(commands: list[bytes], title: str) -> str:
    js = _VIEWER_JS.read_text(encoding="utf-8")
    js = re.sub(r"</(script)", r"<\\/\1", js, flags=re.IGNORECASE)
    payload = json.dumps([base64.b64encode(c).decode("ascii") for c in commands])
    return _HTML.format(csp=_CSP, title=html_lib.escape(title), viewer_js=js, commands=payload)


def remote_urls(text: str) -> list[str]:
    """The ``http(s)://`` and protocol-relative ``//host`` URLs in ``text`` that could be loaded.

    XML namespace names that meshcat's viewer only compares strings against
    (``http://www.w3.org/1999/xhtml``, ``.../2000/svg``) are not counted.
    """
    found = re.findall(r"https?://[^\s\"'<>)]*", text)
    found += re.findall(r"(?:src|href)\s*=\s*[\"']//[^\"']*", text, flags=re.IGNORECASE)
    return [u for u in found if u.rstrip("/") not in _NAMESPACE_URLS]


def write_html(
    robot,
    t,
    q,
    path,
    x_ref_world=None,
    trace_world=None,
    *,
    fps: float = 30.0,
    title: str | None = None,
    camera=None,
    collision=None,
    obstacle_positions=None,
) -> Path:
    """Write one self-contained HTML file that replays the run in any browser, offline.

    The page inlines meshcat's viewer script, every mesh (Collada/STL/OBJ text and textures as
    data URIs) and the animation of :meth:`ArmView.record_animation`; it loads nothing from a
    server or the network (its Content-Security-Policy forbids it). It opens on ``q[0]`` and
    plays the run once, stopping on ``q[-1]``; the "Animations" folder of the controls
    replays or scrubs it.

    Parameters
    ----------
    robot : the :class:`stack.Robot` of the run.
    t : (K,) run times [s]; q : (K, nq) configurations [rad].
    path : the file to write.
    x_ref_world : the desired end-effector path as world points (M, 3) [m], or None.
    trace_world : the actual end-effector trace (M, 3) [m]; None computes it from ``q``.
    fps : animation frames per second [Hz].
    title : the page title (default: ``"<robot name> run"``).
    camera : the camera's world position [m] (see :meth:`ArmView.set_camera`), or None to
        frame the arm, its path, its trace and its obstacles (:meth:`ArmView.frame`).
    collision : the run's :class:`~stack.collision.distance.Collision`, or None: its
        obstacles are drawn and the closest pair's witness segment is keyed at every frame
        (:mod:`stack.viz.obstacle_view`).
    obstacle_positions : (K, 3 n) the obstacles' centres at each sample [m] (an interactive
        run's ``obstacle_position``), or None: they stay where ``collision`` holds them.

    Returns
    -------
    The path written.
    """
    t, q = _check_run(robot, t, q)
    window = OfflineWindow()
    view = ArmView(robot, meshcat.Visualizer(window=window))
    view.display(q[0])
    trace = view.ee_positions(q) if trace_world is None else trace_world
    decorate = None
    if collision is not None:
        from stack.viz.obstacle_view import draw_obstacles

        _, decorate = draw_obstacles(view, collision, t, q, fps, obstacle_positions)
    if camera is not None:
        view.set_camera(camera)
    else:  # the arm, its path, its trace and its obstacles in view
        shown = [trace] if x_ref_world is None else [x_ref_world, trace]
        if collision is not None and collision.obstacles:
            shown.append(collision.obstacle_positions())
        view.frame(np.vstack(shown))
    if x_ref_world is not None:
        view.set_desired_path(x_ref_world)
    view.set_trace(trace)
    view.record_animation(t, q, fps=fps, play=True, decorate=decorate)
    text = window.static_html(title or f"{robot.name} run")
    bad = remote_urls(text)
    if bad:
        raise ViewerError(f"the HTML would load remote resources: {bad[:3]}")
    return write_text(path, text)  # whole or not at all
