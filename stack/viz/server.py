"""A Meshcat server on loopback only, in a child process that never outlives this one.

:func:`start_server` runs meshcat 0.3.2's ``ZMQWebSocketBridge`` through the launcher
``meshcat_server.py`` (run by file path, so the child does not import ``stack``), whose ZMQ and
HTTP/WebSocket ports listen on ``host`` only (default 127.0.0.1; meshcat's own
``meshcat-server`` binds the web port on every interface). A busy port moves to the next free
one, as in meshcat. The child is stopped by :meth:`MeshcatServer.stop`, at interpreter exit,
and when the parent dies (Linux ``PR_SET_PDEATHSIG`` plus a parent-pid watchdog). Unlike
meshcat's, it answers an image request at once with an error while no browser is connected
(meshcat's would block the server for every client) and counts the connected pages. It
answers only its own pages: a request whose ``Host`` (or a websocket's ``Origin``) does not
name the address and port it listens on gets 403 (see ``meshcat_server.refusal``).

:func:`listening_sockets` reads the listening TCP sockets from ``/proc/net/tcp{,6}`` (Linux),
optionally those of one process, so tests and callers can check what a server binds.
Timeouts are in seconds.
"""

from __future__ import annotations

import atexit
import ipaddress
import os
import re
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stack.errors import InvalidArgument, ViewerError
from stack.viz.window import connect

if TYPE_CHECKING:
    import meshcat

__all__ = ["MeshcatServer", "listening_sockets", "start_server"]

DEFAULT_WEB_PORT = 7000  # first HTTP/WebSocket port tried (meshcat's default)
DEFAULT_ZMQ_PORT = 6000  # first ZMQ port tried (meshcat's default)
_LAUNCHER = Path(__file__).with_name("meshcat_server.py")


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
    """Stop every server this process started (at exit; a forked child leaves its parent's)."""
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
    """``port`` as an int in 1..65535, or ``default`` for None; InvalidArgument otherwise."""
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
    """The first ``count`` lines the child prints, within ``timeout`` [s]; else ViewerError."""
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
