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

On start the child prints two lines, ``zmq_url=...`` and ``web_url=...`` (the URLs actually
bound), then sends anything further it prints to stderr. It exits when its parent dies: by
``PR_SET_PDEATHSIG`` (Linux, when asked with ``--pdeathsig``) and by a watchdog thread that polls
the parent's process id every 0.2 s.
"""

from __future__ import annotations

import argparse
import ctypes
import os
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

    import meshcat.servers.zmqserver as zs

    class LoopbackBridge(zs.ZMQWebSocketBridge):
        """meshcat's bridge with the web server bound to ``self.host`` only."""

        def make_app(self):
            app = super().make_app()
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
            super().handle_zmq(frames)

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
