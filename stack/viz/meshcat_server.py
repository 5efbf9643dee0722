"""Child-process launcher of a Meshcat server whose sockets listen on one host only.

Run by :func:`stack.viz.server.start_server` as ``python -u meshcat_server.py ...`` (by
file path, so the child imports meshcat and tornado but not the ``stack`` package; it drops its
own directory from ``sys.path`` first, so that no sibling module shadows one they import).

meshcat 0.3.2's own ``meshcat.servers.zmqserver`` binds its ZMQ socket on ``host`` but calls
``tornado.web.Application.listen(port)`` without an address, so the HTTP/WebSocket port listens
on every interface. Here :class:`LoopbackBridge` subclasses meshcat's ``ZMQWebSocketBridge`` and
makes ``app.listen`` pass ``address=host``; meshcat's own port search (the next port when one
is busy) is kept, starting from the ports given on the command line.

An image request (``capture_image``) while no browser is connected is answered with an error
at once, instead of meshcat's endless retry that blocks every other request. An extra command,
``browsers``, answers how many pages are connected (meshcat's ``wait`` would block the server).

Controls (meshcat's own panel: ``set_control``, ``set_control_value``, ``delete_control``,
which meshcat 0.3.2's bridge does not forward). The command ``control`` (frames: ``control``,
``""``, the msgpack of the viewer command) is sent to every page and kept, so a page that
connects later gets the same panel after the scene. A page's control callback sends
``{"type": "control", "name": ..., "value": ...}`` over its websocket; the bridge queues it
with its arrival time (``received``, ``time.time()`` [s]), and the command ``events`` answers
the queue as JSON and empties it. The command ``batch`` (frames: ``batch``, then command,
path and data for each command) runs many commands for one answer: a live view sends each
frame as one request.

Only this server's own pages reach it (against DNS rebinding: a page served under another name
that resolves to this address would otherwise be same-origin to it). Every request, the page's
files and the websocket handshake alike, passes :func:`refusal` before its handler reads
anything: its ``Host`` header must name the address and port the server listens on
(``127.0.0.1:PORT``, ``localhost:PORT`` or ``--host``'s address), and a websocket's ``Origin``
must be such an ``http://`` origin; anything else is answered 403 (Forbidden).

On start the child prints two lines, ``zmq_url=...`` and ``web_url=...`` (the URLs actually
bound), then sends anything further it prints to stderr. It exits when its parent dies: by
``PR_SET_PDEATHSIG`` (Linux, when asked with ``--pdeathsig``) and by a watchdog thread that polls
the parent's process id every 0.2 s.
"""

from __future__ import annotations

import argparse
import ctypes
import ipaddress
import os
import re
import signal
import sys
import threading
import time

# Run by path, Python puts this file's directory first on sys.path, where a sibling module
# could shadow one that meshcat, tornado or IPython import (and pull in ``stack``). Only the
# standard modules above precede this line.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _set_parent_death_signal(sig: int = signal.SIGTERM) -> bool:
    """Ask the Linux kernel to send ``sig`` to this process when its parent thread exits."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int, period: float = 0.2) -> None:
    """Exit this process as soon as it is re-parented (its parent died)."""
    while True:
        if os.getppid() != parent_pid:
            os._exit(0)
        time.sleep(period)


LOOPBACK_NAMES = ("127.0.0.1", "localhost")


def allowed_authority(authority: str | None, host: str, port: int) -> bool:
    """True when ``authority`` (a ``Host`` header, or an ``Origin`` after its ``http://``) names
    the server listening on ``host`` and ``port``.

    The name must be 127.0.0.1, localhost or ``host`` itself; with ``host`` 0.0.0.0 (every
    interface) any IPv4 address too (an address, unlike a name, cannot be rebound by DNS). The
    port must be ``port``, written as a browser writes it (no port at all for port 80).
    """
    if authority is None:
        return False
    authority = authority.strip().lower()
    name, sep, port_text = authority.rpartition(":")
    if not sep:
        name, port_text = authority, "80"
    if port_text != str(port):
        return False
    if name in LOOPBACK_NAMES or name == host:
        return True
    if host == "0.0.0.0" and re.fullmatch(r"[0-9.]+", name):
        try:
            ipaddress.IPv4Address(name)
        except ValueError:
            return False
        return True
    return False


def refusal(host_header: str | None, origin: str | None, host: str, port: int,
            websocket: bool) -> str | None:
    """Why a request must be refused (403), or None to serve it: the one rule of this server
    for its pages and its websocket (see :func:`allowed_authority`).

    Parameters
    ----------
    host_header : the request's ``Host`` header (None when absent: refused).
    origin : its ``Origin`` header; checked for a websocket handshake only, where it is
        required (every browser sends it) and must be ``http://`` + an allowed authority.
    host, port : the address and port the server listens on.
    websocket : True for the websocket handshake.
    """
    where = f"{host}:{port}"
    if not allowed_authority(host_header, host, port):
        return f"Host {host_header!r} does not name this server ({where})"
    if websocket:
        scheme, sep, authority = (origin or "").partition("://")
        if not (sep and scheme.lower() == "http" and allowed_authority(authority, host, port)):
            return f"websocket Origin {origin!r} is not this server's page (http://{where})"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=7000, help="first web port to try")
    parser.add_argument("--zmq-port", type=int, default=6000, help="first ZMQ port to try")
    parser.add_argument("--parent-pid", type=int, default=None)
    parser.add_argument("--pdeathsig", action="store_true")
    args = parser.parse_args(argv)

    if args.parent_pid is not None:
        if args.pdeathsig:
            _set_parent_death_signal(signal.SIGTERM)
        if os.getppid() != args.parent_pid:  # the parent died before prctl took effect
            return 0
        threading.Thread(target=_watch_parent, args=(args.parent_pid,), daemon=True).start()

    import json

    import meshcat.servers.zmqserver as zs
    import tornado.web
    import tornado.websocket
    import umsgpack

    class Guard:
        """A handler that refuses (403) a request :func:`refusal` refuses, in ``prepare``:
        before its method runs, so before a websocket handshake and any message."""

        def refused(self) -> str | None:
            headers = self.request.headers
            return refusal(headers.get("Host"), headers.get("Origin"), self.bridge.host,
                           self.bridge.fileserver_port,
                           isinstance(self, tornado.websocket.WebSocketHandler))

        def prepare(self):
            why = self.refused()
            if why is not None:
                raise tornado.web.HTTPError(403, "%s", why)
            return super().prepare()

    class GuardedFiles(Guard, zs.StaticFileHandlerNoCache):
        """meshcat's page and its files."""

        def initialize(self, bridge, **kwargs):
            self.bridge = bridge
            super().initialize(**kwargs)

    class NotFound(Guard, tornado.web.RequestHandler):
        """Any other path: 404, after the same check (a foreign Host gets 403 everywhere)."""

        def initialize(self, bridge):
            self.bridge = bridge

        def prepare(self):
            super().prepare()
            raise tornado.web.HTTPError(404)

    class _Muted:
        """A reply socket that drops the replies of the commands of a batch."""

        def send(self, *args, **kwargs):
            pass

    class ControlHandler(Guard, zs.WebSocketHandler):
        """meshcat's websocket handler, which also takes a page's control messages and sends
        the kept controls to a page that opens; only from this server's own pages (Guard)."""

        def check_origin(self, origin):
            return self.refused() is None  # (prepare has refused any other already)

        def open(self):
            # small messages at once: with Nagle's algorithm and the page's delayed ACKs a
            # frame's transforms reached the page in bursts 100-150 ms apart
            self.set_nodelay(True)
            super().open()
            for data in self.bridge.controls.values():
                self.write_message(data, binary=True)

        def on_message(self, message):
            try:
                event = json.loads(message)
            except ValueError:
                return
            if isinstance(event, dict) and event.get("type") == "control":
                event["received"] = time.time()
                self.bridge.events.append(event)
                return
            super().on_message(message)

    class LoopbackBridge(zs.ZMQWebSocketBridge):
        """meshcat's bridge with the web server bound to ``self.host`` only, answering only
        requests that name it (:class:`Guard`)."""

        def make_app(self):
            self.controls = {}  # control name → its latest command, for pages that open later
            self.events = []  # the pages' control messages not yet fetched
            app = tornado.web.Application([
                (r"/static/(.*)", GuardedFiles,
                 {"bridge": self, "path": zs.VIEWER_ROOT, "default_filename": zs.VIEWER_HTML}),
                (r"/", ControlHandler, {"bridge": self}),
            ], default_handler_class=NotFound, default_handler_args={"bridge": self})
            listen = app.listen

            def listen_on_host(port, **kwargs):
                kwargs.setdefault("address", self.host)
                return listen(port, **kwargs)

            app.listen = listen_on_host
            return app

        def handle_zmq(self, frames):
            # meshcat re-queues an image request every 0.3 s until a browser connects, and its
            # REP socket cannot take another request meanwhile: the server hangs for everyone.
            if frames and frames[0] == b"capture_image" and not self.websocket_pool:
                self.zmq_socket.send(b"error: no browser is connected")
                return
            if frames and frames[0] == b"browsers":  # ours: how many pages are connected
                self.zmq_socket.send(str(len(self.websocket_pool)).encode())
                return
            if frames and frames[0] == b"control" and len(frames) == 3:  # ours: the panel
                self.keep_control(frames[2])
                for websocket in self.websocket_pool:
                    websocket.write_message(frames[2], binary=True)
                self.zmq_socket.send(b"ok")
                return
            if frames and frames[0] == b"batch":  # ours: many commands, one answer
                self.handle_batch(frames[1:])
                return
            if frames and frames[0] == b"events":  # ours: the pages' control messages
                events, self.events = self.events, []
                self.zmq_socket.send(json.dumps(events).encode())
                return
            super().handle_zmq(frames)

        def handle_batch(self, frames):
            """Each (command, path, data) triple as if sent alone, then one "ok" (meshcat's
            own handling runs with its reply muted)."""
            socket = self.zmq_socket
            self.zmq_socket = _Muted()
            try:
                for i in range(0, len(frames) - 2, 3):
                    self.handle_zmq(frames[i:i + 3])
            finally:
                self.zmq_socket = socket
            socket.send(b"ok")

        def keep_control(self, data):
            command = umsgpack.unpackb(data)
            name, kind = command.get("name"), command.get("type")
            if kind == "set_control":
                self.controls[name] = data
            elif kind == "delete_control":
                self.controls.pop(name, None)
            elif kind == "set_control_value" and name in self.controls:
                kept = umsgpack.unpackb(self.controls[name])
                kept["value"] = command.get("value")
                self.controls[name] = umsgpack.packb(kept)

    # meshcat reads these module constants when it searches for a free port
    zs.DEFAULT_FILESERVER_PORT = args.port
    zs.DEFAULT_ZMQ_PORT = args.zmq_port
    bridge = LoopbackBridge(host=args.host)
    sys.stdout.write(f"zmq_url={bridge.zmq_url}\nweb_url={bridge.web_url}\n")
    sys.stdout.flush()
    os.dup2(2, 1)  # later prints (meshcat's) go to stderr, not to the parent's pipe
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
