"""Meshcat views of an arm: a loopback-only server, a live view, and self-contained HTML replays.

Three parts:

* :func:`start_server` runs a Meshcat server (meshcat 0.3.2's ``ZMQWebSocketBridge``) in a
  child process whose ZMQ and HTTP/WebSocket ports listen on ``host`` only (default
  127.0.0.1; meshcat's own ``meshcat-server`` binds the web port on every interface). The
  child is stopped by :meth:`MeshcatServer.stop`, at interpreter exit, and when the parent dies
  (Linux ``PR_SET_PDEATHSIG`` plus a parent-pid watchdog). :func:`connect` attaches to a
  running server with receive/send timeouts, so nothing blocks forever.
* :class:`ArmView` loads the arm's visual geometry (meshes or URDF primitives, through
  ``pinocchio.visualize.MeshcatVisualizer``) into a ``meshcat.Visualizer`` and shows
  configurations, a desired path, the end effector's trace, real-time playback
  (:meth:`ArmView.play`) and a browser-side animation (:meth:`ArmView.record_animation`).
* :func:`write_html` builds the same scene with no server at all (:class:`OfflineWindow`
  keeps the commands in memory) and writes one HTML file that inlines meshcat's viewer
  (``main.min.js``), every mesh and the animation: it replays in any browser with no server
  and no network (a Content-Security-Policy forbids every remote load).

Coordinates
-----------
Scene paths: the arm's geometry ``g`` is the node ``/meshcat/<root>/visuals/<g.name>`` (root
``"arm"`` by default), the desired path ``/meshcat/<root>_desired_path``, the trace
``/meshcat/<root>_ee_trace``. Each geometry node's transform is Pinocchio's world placement
``oMg`` (``pin.updateGeometryPlacements``) times ``diag(meshScale, 1)``; the node's child
``<object>`` holds the mesh with its intrinsic transform (e.g. meshcat's y-axis cylinders
turned to Pinocchio's z axis). In the browser, three.js's world is y-up: meshcat's scene root is
rotated by Rx(-90°), so a node's ``matrixWorld`` is ``Rx(-pi/2) @ oMg @ diag(meshScale, 1)``.
Lengths are in metres, times in seconds, angles in radians.

meshcat 0.3.2 pitfalls handled here: ``Visualizer.close`` does not exist (use
:meth:`ArmView.close` or :func:`close_viewer`); ``get_image`` waits for a browser forever and
meanwhile blocks the server for every client (our server answers it with an error when no
browser is connected, and our windows time out); Pinocchio's camera helpers call methods
meshcat 0.3.2 lacks (use :meth:`ArmView.set_camera`).
"""

from __future__ import annotations

import atexit
import base64
import html as html_lib
import io
import ipaddress
import json
import os
import re
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import umsgpack
import zmq

with warnings.catch_warnings():  # meshcat 0.3.2 imports zmq.eventloop.ioloop (deprecated)
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
    from meshcat.animation import Animation
    from meshcat.commands import CaptureImage
    from meshcat.servers.tree import SceneTree, find_node, walk
    from meshcat.visualizer import ViewerWindow
    from pinocchio.visualize import MeshcatVisualizer

from stack.errors import InvalidArgument, ViewerError
from stack.viz import _MESHCAT_NAMES  # the public names, listed once (lazy import)

__all__ = sorted(_MESHCAT_NAMES)

DEFAULT_WEB_PORT = 7000  # first HTTP/WebSocket port tried (meshcat's default)
DEFAULT_ZMQ_PORT = 6000  # first ZMQ port tried (meshcat's default)
SCENE_ROOT_ROTATION = np.array(  # three.js world ← meshcat world: Rx(-pi/2)
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)
_LAUNCHER = Path(__file__).with_name("meshcat_server.py")
_VIEWER_JS = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
_LOOP_ONCE = 2200  # THREE.LoopOnce
_LOOP_REPEAT = 2201  # THREE.LoopRepeat
# XML namespace names that main.min.js compares against; they are identifiers, never loaded
_NAMESPACE_URLS = {"http://www.w3.org/1999/xhtml", "http://www.w3.org/2000/svg"}


# ===================================================================== server
def _proc_listening() -> list[tuple[str, int, int]]:
    """Every listening TCP socket of this network namespace as (host, port, inode)."""
    out = []
    for name, family in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 6)):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) < 10 or fields[3] != "0A":  # 0A: TCP_LISTEN
                continue
            addr_hex, port_hex = fields[1].split(":")
            raw = bytes.fromhex(addr_hex)
            if family == 4:
                host = ipaddress.IPv4Address(raw[::-1]).compressed
            else:
                words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
                host = ipaddress.IPv6Address(words).compressed
            out.append((host, int(port_hex, 16), int(fields[9])))
    return out


def listening_sockets(pid: int | None = None) -> list[tuple[str, int]]:
    """The TCP sockets in LISTEN state, from ``/proc/net/tcp`` and ``/proc/net/tcp6`` (Linux).

    Parameters
    ----------
    pid : only the sockets this process holds open (matched by socket inode through
        ``/proc/<pid>/fd``); None for every process.

    Returns
    -------
    A sorted list of ``(host, port)``, e.g. ``[("127.0.0.1", 6000), ("127.0.0.1", 7000)]``.
    """
    entries = _proc_listening()
    if pid is not None:
        inodes = set()
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            return []
        for fd in fds:
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(int(target[8:-1]))
        entries = [e for e in entries if e[2] in inodes]
    return sorted({(host, port) for host, port, _ in entries})


def _pid_alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        return state not in ("Z", "X")
    except (OSError, IndexError):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


_LIVE_SERVERS: dict[int, MeshcatServer] = {}
_LIVE_LOCK = threading.Lock()


def _stop_all_servers() -> None:
    with _LIVE_LOCK:
        servers = list(_LIVE_SERVERS.values())
    for server in servers:
        if server._owner == os.getpid():  # not in a forked child: the server is its parent's
            server.stop()


atexit.register(_stop_all_servers)


class MeshcatServer:
    """A Meshcat server running in a child process (see :func:`start_server`).

    Attributes
    ----------
    web_url : the page to open in a browser, as the server reports it (e.g.
        ``"http://127.0.0.1:7001/static/"`` when port 7000 was busy).
    zmq_url : where a ``meshcat.Visualizer`` sends commands (e.g. ``"tcp://127.0.0.1:6000"``).
    pid : the child's process id.
    host : the address both ports listen on.
    """

    def __init__(self, proc: subprocess.Popen, web_url: str, zmq_url: str, host: str, log):
        self._proc: subprocess.Popen | None = proc
        self._log = log
        self.pid = proc.pid
        self.web_url = web_url
        self.zmq_url = zmq_url
        self.host = host
        self._lock = threading.Lock()
        self._owner = os.getpid()
        with _LIVE_LOCK:
            _LIVE_SERVERS[self.pid] = self

    @property
    def web_port(self) -> int:
        """The HTTP/WebSocket port."""
        return int(re.search(r":(\d+)/", self.web_url).group(1))

    @property
    def zmq_port(self) -> int:
        """The ZMQ port."""
        return int(self.zmq_url.rsplit(":", 1)[1])

    @property
    def running(self) -> bool:
        """True while the child process runs."""
        return self._proc is not None and self._proc.poll() is None

    def listening(self) -> list[tuple[str, int]]:
        """The child's listening sockets as ``(host, port)`` (Linux ``/proc``)."""
        return listening_sockets(self.pid) if self.running else []

    def visualizer(self, timeout: float = 30.0) -> meshcat.Visualizer:
        """A new ``meshcat.Visualizer`` connected to this server (see :func:`connect`)."""
        return connect(self.zmq_url, timeout=timeout)

    def log(self) -> str:
        """What the child has written to stderr so far (meshcat's messages)."""
        if self._log is None or self._log.closed:
            return ""
        self._log.flush()
        self._log.seek(0)
        return self._log.read().decode("utf-8", "replace")

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the child by its process id: SIGTERM, wait ``timeout`` [s], then SIGKILL.

        Idempotent: a second call, or a call after the child died, does nothing.
        """
        with self._lock:
            proc, self._proc = self._proc, None
            if proc is None:
                return
            try:
                if proc.poll() is None:
                    try:
                        os.kill(proc.pid, signal.SIGTERM)
                    except ProcessLookupError:
                        pass
                    try:
                        proc.wait(timeout)
                    except subprocess.TimeoutExpired:
                        try:
                            os.kill(proc.pid, signal.SIGKILL)
                        except ProcessLookupError:
                            pass
                        proc.wait(timeout)
            finally:
                if proc.stdout is not None:
                    proc.stdout.close()
                if self._log is not None:
                    self._log.close()
                with _LIVE_LOCK:
                    _LIVE_SERVERS.pop(self.pid, None)

    def __enter__(self) -> MeshcatServer:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        return f"MeshcatServer(pid={self.pid}, web_url={self.web_url!r}, {state})"


def _check_port(name: str, port, default: int) -> int:
    if port is None:
        return default
    if isinstance(port, bool) or not isinstance(port, (int, np.integer)) or not 0 < port < 65536:
        raise InvalidArgument(f"{name} must be an integer in 1..65535, got {port!r}")
    return int(port)


def start_server(
    host: str = "127.0.0.1",
    port: int | None = None,
    *,
    zmq_port: int | None = None,
    timeout: float = 20.0,
) -> MeshcatServer:
    """Start a Meshcat server whose ports listen on ``host`` only.

    Parameters
    ----------
    host : an IPv4 address to listen on; the default, loopback, keeps the viewer off the
        network.
    port : the first HTTP/WebSocket port to try (default 7000); a busy port silently moves to
        the next free one, and ``web_url`` says which was taken.
    zmq_port : the first ZMQ port to try (default 6000), same rule.
    timeout : how long to wait for the child to report its URLs [s].

    Returns
    -------
    A running :class:`MeshcatServer`; use it as a context manager or call ``stop()``. It is
    also stopped at interpreter exit and when this process dies (Linux).

    Raises
    ------
    InvalidArgument : ``host`` is not an IPv4 address, or a port is out of range.
    ViewerError : the child exited or did not report within ``timeout``.
    """
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        addr = None
    if addr is None or addr.version != 4:
        raise InvalidArgument(f"host must be an IPv4 address such as '127.0.0.1', got {host!r}")
    web_port = _check_port("port", port, DEFAULT_WEB_PORT)
    zmq_first = _check_port("zmq_port", zmq_port, DEFAULT_ZMQ_PORT)
    cmd = [
        sys.executable,
        "-u",
        str(_LAUNCHER),
        "--host",
        str(addr),
        "--port",
        str(web_port),
        "--zmq-port",
        str(zmq_first),
        "--parent-pid",
        str(os.getpid()),
    ]
    # PR_SET_PDEATHSIG fires when the *thread* that forked the child exits: ask for it only
    # from the main thread (the parent-pid watchdog covers the other cases).
    if sys.platform.startswith("linux") and threading.current_thread() is threading.main_thread():
        cmd.append("--pdeathsig")
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=log,
        start_new_session=True,  # its own process group: a terminal's Ctrl-C goes to us only
    )
    server = MeshcatServer(proc, "", "", str(addr), log)
    try:
        lines = _read_lines(proc, 2, timeout)
        urls = dict(line.split("=", 1) for line in lines if "=" in line)
        server.zmq_url, server.web_url = urls["zmq_url"], urls["web_url"]
    except (ViewerError, KeyError) as exc:
        text = server.log()
        server.stop()
        msg = f"the Meshcat server did not start: {exc}; its output: {text!r}"
        raise ViewerError(msg) from None
    return server


def _read_lines(proc: subprocess.Popen, count: int, timeout: float) -> list[str]:
    fd = proc.stdout.fileno()
    buf = b""
    deadline = time.monotonic() + timeout
    while buf.count(b"\n") < count:
        left = deadline - time.monotonic()
        if left <= 0:
            raise ViewerError(f"no URLs reported within {timeout:g} s")
        ready, _, _ = select.select([fd], [], [], min(left, 0.2))
        if ready:
            chunk = os.read(fd, 4096)
            if not chunk:
                raise ViewerError(f"the server exited with status {proc.wait()}")
            buf += chunk
        elif proc.poll() is not None:
            raise ViewerError(f"the server exited with status {proc.returncode}")
    return buf.decode("utf-8", "replace").splitlines()[:count]


# ===================================================================== windows
class _TimeoutWindow(ViewerWindow):
    """meshcat's ZMQ window with receive/send timeouts (meshcat 0.3.2 blocks forever)."""

    def __init__(self, zmq_url: str, timeout: float):
        self.server_proc = None
        self.zmq_url = zmq_url
        self.timeout = float(timeout)
        self.zmq_socket = None
        self.connect_zmq()
        self.web_url = self._call(ViewerWindow.request_web_url)
        self.connect_zmq()  # as meshcat does: the URL request disturbs the first socket

    def connect_zmq(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
        sock = self.context.socket(zmq.REQ)
        ms = max(1, int(self.timeout * 1000))
        sock.setsockopt(zmq.RCVTIMEO, ms)
        sock.setsockopt(zmq.SNDTIMEO, ms)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.REQ_RELAXED, 1)  # a new request may follow a timed-out one
        sock.setsockopt(zmq.REQ_CORRELATE, 1)
        sock.connect(self.zmq_url)
        self.zmq_socket = sock

    def _call(self, method, *args):
        if self.zmq_socket is None:
            raise ViewerError(f"the connection to {self.zmq_url} is closed")
        try:
            return method(self, *args)
        except zmq.Again:
            raise ViewerError(
                f"no answer from the Meshcat server at {self.zmq_url} within {self.timeout:g} s"
            ) from None

    def send(self, command) -> None:
        self._call(ViewerWindow.send, command)

    def get_scene(self) -> str:
        return self._call(ViewerWindow.get_scene)

    def get_image(self):
        """The browser's canvas as a PIL image; raises ViewerError when no browser is there."""

        def request(window):
            cmd = CaptureImage().lower()
            window.zmq_socket.send_multipart(
                [cmd["type"].encode("utf-8"), b"", umsgpack.packb(cmd)]
            )
            return window.zmq_socket.recv()

        reply = self._call(request)
        if reply.startswith(b"error"):
            raise ViewerError(f"the Meshcat server cannot capture an image: {reply.decode()}")
        from PIL import Image

        return Image.open(io.BytesIO(reply))

    def wait(self) -> str:
        return self._call(ViewerWindow.wait)

    def browsers(self) -> int:
        """How many browser pages are connected (a command of our launcher only)."""

        def request(window):
            window.zmq_socket.send(b"browsers")
            return window.zmq_socket.recv()

        reply = self._call(request)
        if not reply.isdigit():
            raise ViewerError(f"this Meshcat server cannot count its browsers: {reply!r}")
        return int(reply)

    def close(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
            self.zmq_socket = None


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
        in tree order, then the animations."""
        scene, animations = [], []
        for node in walk(self.tree):
            if node.object is not None:
                scene.append(node.object)
            scene.extend(node.properties)
            if node.transform is not None:
                scene.append(node.transform)
            if node.animation is not None:
                animations.append(node.animation)
        return scene + animations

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


def connect(zmq_url: str, timeout: float = 30.0) -> meshcat.Visualizer:
    """A ``meshcat.Visualizer`` for a running server, whose every request times out.

    Parameters
    ----------
    zmq_url : the server's ZMQ address, e.g. ``"tcp://127.0.0.1:6000"``.
    timeout : the longest wait for one answer of the server [s].

    Raises
    ------
    ViewerError : the server did not answer within ``timeout``.
    """
    if not isinstance(zmq_url, str) or not zmq_url.startswith(("tcp://", "ipc://")):
        raise InvalidArgument(f"zmq_url must look like 'tcp://127.0.0.1:6000', got {zmq_url!r}")
    return meshcat.Visualizer(window=_TimeoutWindow(zmq_url, timeout))


def close_viewer(viewer: meshcat.Visualizer) -> None:
    """Close a visualizer's connection (meshcat 0.3.2 has no ``Visualizer.close``)."""
    close = getattr(viewer.window, "close", None)
    if close is not None:
        close()
    elif getattr(viewer.window, "zmq_socket", None) is not None:
        viewer.window.zmq_socket.close(linger=0)


# ===================================================================== runs
def _check_run(robot, t, q) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise InvalidArgument(f"t must be a 1-D array of times [s], got shape {t.shape}")
    if q.ndim != 2 or q.shape != (t.size, robot.nq):
        raise InvalidArgument(
            f"q must have shape (len(t), nq) = ({t.size}, {robot.nq}), got {q.shape}"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise InvalidArgument("t and q must be finite")
    if np.any(np.diff(t) < 0):
        raise InvalidArgument("t must be non-decreasing")
    return t, q


def _check_points(name: str, points) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
        raise InvalidArgument(f"{name} must have shape (K, 3) of world points [m], got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InvalidArgument(f"{name} must be finite")
    return pts


def animation_frames(robot, t, q, fps: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """The configurations an animation shows: ``q`` resampled at ``fps`` frames per second.

    Frame ``k`` is at run time ``t[0] + min(k / fps, t[-1] - t[0])``, interpolated on the
    configuration manifold (``pin.interpolate``); the last frame, number
    ``ceil((t[-1] - t[0]) * fps)``, is exactly ``q[-1]``.

    Returns
    -------
    times : (N,) run times of the frames [s]; ``qs`` : (N, nq) configurations.
    """
    t, q = _check_run(robot, t, q)
    if not fps > 0:
        raise InvalidArgument(f"fps must be positive, got {fps!r}")
    duration = float(t[-1] - t[0])
    last = max(1, int(np.ceil(duration * fps - 1e-9)))
    times = t[0] + np.minimum(np.arange(last + 1) / fps, duration)
    qs = np.empty((last + 1, robot.nq))
    for k, tk in enumerate(times):
        i = int(np.searchsorted(t, tk, side="right")) - 1
        i = min(max(i, 0), t.size - 1)
        if i >= t.size - 1 or t[i + 1] == t[i]:
            qs[k] = q[i]
        else:
            alpha = (tk - t[i]) / (t[i + 1] - t[i])
            qs[k] = pin.interpolate(robot.model, q[i], q[i + 1], alpha)
    qs[-1] = q[-1]
    return times, qs


class _SetAnimation:
    """meshcat's SetAnimation with three.js's loop mode and clamping exposed."""

    def __init__(self, animation: Animation, play: bool, repetitions: int):
        self.animation, self.play, self.repetitions = animation, play, repetitions

    def lower(self) -> dict:
        once = self.repetitions == 1
        return {
            "type": "set_animation",
            "animations": self.animation.lower(),
            "options": {
                "play": bool(self.play),
                "repetitions": int(self.repetitions),
                "loopMode": _LOOP_ONCE if once else _LOOP_REPEAT,
                "clampWhenFinished": True,
            },
            "path": "",
        }


# ===================================================================== the arm
def default_camera(robot) -> np.ndarray:
    """A camera position that frames the arm [m]: its reach times (0.8, −1.7, 0.8).

    The reach is the sum of the joint offsets along the chain to the end effector (0.9 m for
    ``two_link``); the camera looks at the world origin, from −y (the planar arms move in
    the world x–z plane).
    """
    model = robot.model
    reach = float(np.linalg.norm(model.frames[robot.ee_frame_id].placement.translation))
    j = model.frames[robot.ee_frame_id].parentJoint
    while j > 0:
        reach += float(np.linalg.norm(model.jointPlacements[j].translation))
        j = model.parents[j]
    reach = max(reach, 0.3)
    return reach * np.array([0.8, -1.7, 0.8])


class ArmView:
    """An arm in a Meshcat scene: its visual geometry, a desired path and the end effector's trace.

    Parameters
    ----------
    robot : a :class:`stack.Robot`; its ``visual_model`` (meshes or URDF primitives) is loaded.
    viewer : a ``meshcat.Visualizer`` (from :func:`connect`, or on an :class:`OfflineWindow`),
        a :class:`MeshcatServer`, or a ZMQ URL.
    root : the scene node under ``/meshcat`` that holds the arm.
    color : an RGBA colour (0..1) for every geometry instead of the URDF's materials.
    camera : ``"auto"`` (a view of the arm's reach from −y, :func:`default_camera`), a world
        position [m] (see :meth:`set_camera`), or None to leave meshcat's camera.

    Attributes
    ----------
    node_paths : geometry name → its full scene path (``/meshcat/<root>/visuals/<name>``).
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
        self._viz = MeshcatVisualizer(robot.model, None, self.visual_model)
        self._viz.initViewer(viewer=viewer)
        self._viz.loadViewerModel(rootNodeName=root, visual_color=color)
        self._names = {
            g.name: self._viz.getViewerNodeName(g, pin.GeometryType.VISUAL)
            for g in self.visual_model.geometryObjects
        }
        self.node_paths = {n: viewer[rel].path.lower() for n, rel in self._names.items()}
        self._trace_points = np.zeros((0, 3))
        self.q = None
        self.display(robot.home)
        if isinstance(camera, str) and camera == "auto":
            camera = default_camera(robot)
        if camera is not None:
            self.set_camera(camera)

    # ------------------------------------------------------------- kinematics
    def node_matrices(self, q) -> dict[str, np.ndarray]:
        """Each geometry node's 4×4 transform at ``q`` in meshcat's world (z up) [m]:
        ``oMg @ diag(meshScale, 1)``."""
        q = self.robot.check_q(q)
        pin.forwardKinematics(self.robot.model, self._data, q)
        pin.updateGeometryPlacements(self.robot.model, self._data, self.visual_model, self._gdata)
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
        pts = points if len(points) > 1 else np.vstack([points, points])
        geometry = mg.PointsGeometry(np.ascontiguousarray(pts.T, dtype=np.float32))
        self.viewer[name].set_object(mg.Line(geometry, mg.LineBasicMaterial(color=color)))

    def set_desired_path(self, points, color: int = 0x2CA02C) -> None:
        """Draw the desired end-effector path: a polyline through world points (K, 3) [m]."""
        self._line(f"{self.root}_desired_path", _check_points("points", points), color)

    def clear_desired_path(self) -> None:
        """Remove the desired path."""
        self.viewer[f"{self.root}_desired_path"].delete()

    def set_trace(self, points, color: int = 0xD62728) -> None:
        """Draw the end effector's actual trace: a polyline through world points (K, 3) [m]."""
        pts = _check_points("points", points)
        self._trace_points = pts
        self._line(f"{self.root}_ee_trace", pts, color)

    def clear_trace(self) -> None:
        """Remove the trace."""
        self._trace_points = np.zeros((0, 3))
        self.viewer[f"{self.root}_ee_trace"].delete()

    def set_camera(self, position, *, zoom: float | None = None) -> None:
        """Put the default camera at a world position [m] (it keeps looking at the origin).

        meshcat 0.3.2's camera node is expressed in three.js's y-up frame, so the world point
        (x, y, z) is set as (x, z, -y).
        """
        p = np.asarray(position, dtype=float).reshape(3)
        cam = self.viewer["/Cameras/default/rotated/<object>"]
        cam.set_property("position", [float(p[0]), float(p[2]), float(-p[1])])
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
        while True:
            now = time.monotonic()
            i = int(np.searchsorted(run, (now - start) * speed, side="right")) - 1
            i = min(max(i, 0), t.size - 1)
            if i > shown:
                self.display(q[i])
                if trace:
                    keep = np.linspace(0, i, min(i + 1, max(2, max_trace_points)))
                    self.set_trace(ee[np.unique(np.round(keep).astype(int))])
                shown, last_sent = i, time.monotonic()
            if shown >= t.size - 1:
                break
            due = start + run[shown + 1] / speed
            wake = max(due, last_sent + 1.0 / max_rate)
            delay = wake - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        return time.monotonic() - start

    def record_animation(
        self, t, q, fps: float = 30.0, *, play: bool = True, repetitions: int = 1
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

        Returns
        -------
        The Animation (clips keyed by scene path; keyframe ``k`` at ``k / fps`` s).
        """
        if not isinstance(repetitions, (int, np.integer)) or repetitions < 1:
            raise InvalidArgument(f"repetitions must be a positive integer, got {repetitions!r}")
        _, qs = animation_frames(self.robot, t, q, fps)
        anim = Animation(default_framerate=fps)
        previous: dict[str, np.ndarray] = {}
        for k, qk in enumerate(qs):
            pin.forwardKinematics(self.robot.model, self._data, qk)
            pin.updateGeometryPlacements(
                self.robot.model, self._data, self.visual_model, self._gdata
            )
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
        self.viewer.window.send(_SetAnimation(anim, play, int(repetitions)))
        return anim


# ===================================================================== HTML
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
    camera : the camera's world position [m] (see :meth:`ArmView.set_camera`), or None.

    Returns
    -------
    The path written.
    """
    t, q = _check_run(robot, t, q)
    window = OfflineWindow()
    view = ArmView(robot, meshcat.Visualizer(window=window))
    view.display(q[0])
    if camera is not None:
        view.set_camera(camera)
    if x_ref_world is not None:
        view.set_desired_path(x_ref_world)
    view.set_trace(view.ee_positions(q) if trace_world is None else trace_world)
    view.record_animation(t, q, fps=fps, play=True)
    text = window.static_html(title or f"{robot.name} run")
    bad = remote_urls(text)
    if bad:
        raise ViewerError(f"the HTML would load remote resources: {bad[:3]}")
    out = Path(path)
    out.write_text(text, encoding="utf-8")
    return out
