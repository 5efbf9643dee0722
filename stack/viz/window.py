"""Connections to a running Meshcat server whose every request times out.

:func:`connect` gives a ``meshcat.Visualizer`` on a :class:`_TimeoutWindow`: meshcat 0.3.2's
ZMQ window with receive/send timeouts, so no request blocks forever (meshcat's own blocks until
the server answers). Its ``get_image`` raises ViewerError when no browser is connected (our
server answers at once; meshcat's waits for a browser and meanwhile serves no other client),
``browsers()`` asks our launcher how many pages are connected, ``send_control`` puts a
control in the page's panel and ``events()`` fetches what the pages' controls sent.

meshcat 0.3.2 has no ``Visualizer.close``: use :func:`close_viewer` (for any window, also
:class:`stack.viz.html_page.OfflineWindow`, the window with no server). Timeouts are in seconds.
"""

from __future__ import annotations

import contextlib
import io
import json
import warnings

import umsgpack
import zmq

with warnings.catch_warnings():  # meshcat 0.3.2 imports zmq.eventloop.ioloop (deprecated)
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    from meshcat.commands import CaptureImage
    from meshcat.visualizer import ViewerWindow

from stack.errors import InvalidArgument, ViewerError

__all__ = ["close_viewer", "connect"]


class _TimeoutWindow(ViewerWindow):
    """meshcat's ZMQ window with receive/send timeouts (meshcat 0.3.2 blocks forever)."""

    def __init__(self, zmq_url: str, timeout: float):
        self._batch: list[bytes] | None = None  # commands collected by batch()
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
        if self._batch is not None:
            cmd = command.lower()
            self._batch += [cmd["type"].encode("utf-8"), cmd["path"].encode("utf-8"),
                            umsgpack.packb(cmd)]
            return
        self._call(ViewerWindow.send, command)

    @contextlib.contextmanager
    def batch(self):
        """Inside the block, commands (``send``, ``send_control``) are collected and sent
        together as one request at its end (our launcher's ``batch``): a frame of a live view
        costs one round trip instead of one per node."""
        if self._batch is not None:  # (nested: the outer block sends)
            yield
            return
        self._batch = []
        try:
            yield
        finally:
            frames, self._batch = self._batch, None
        if frames:
            def request(window):
                window.zmq_socket.send_multipart([b"batch", *frames])
                return window.zmq_socket.recv()

            reply = self._call(request)
            if reply != b"ok":
                raise ViewerError(f"this Meshcat server cannot take a batch: {reply!r}")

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

    def send_control(self, command: dict) -> None:
        """Send a panel command (``set_control``, ``set_control_value``, ``delete_control``:
        a dict as meshcat's viewer reads it) to every page; our launcher keeps it for pages
        that connect later."""

        if self._batch is not None:
            self._batch += [b"control", b"", umsgpack.packb(command)]
            return

        def request(window):
            window.zmq_socket.send_multipart([b"control", b"", umsgpack.packb(command)])
            return window.zmq_socket.recv()

        reply = self._call(request)
        if reply != b"ok":
            raise ViewerError(f"this Meshcat server does not take panel controls: {reply!r}")

    def events(self) -> list[dict]:
        """The pages' control messages since the last call, oldest first (our launcher
        only): ``{"type": "control", "name", "value", "received"}`` (``time.time()`` [s])."""

        def request(window):
            window.zmq_socket.send(b"events")
            return window.zmq_socket.recv()

        reply = self._call(request)
        try:
            events = json.loads(reply)
        except ValueError:
            raise ViewerError(f"this Meshcat server cannot report control events: {reply!r}") \
                from None
        return events

    def close(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
            self.zmq_socket = None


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

