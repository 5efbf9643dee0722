"""The viewer answers only its own pages (against DNS rebinding): a hand-written HTTP request or
websocket upgrade over loopback, whose ``Host`` and ``Origin`` can be forged, gets 403 unless
they name the address and port the server listens on, and a control message sent after a
refused handshake moves nothing in a ``track.py --interactive`` run. The good names still
work (the printed URL in Chromium: tests/test_browser.py, tests/test_interactive_browser.py).
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stack.viz.meshcat_server import allowed_authority, refusal
from stack.viz.server import _pid_alive, listening_sockets, start_server

ROOT = Path(__file__).resolve().parents[1]
TRACK = ROOT / "scripts" / "track.py"
EVIL = "rebind.example"  # a name an attacker's DNS would resolve to 127.0.0.1
WS_GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"  # RFC 6455


# ----------------------------------------------------------------- a raw client
def connect(port: int, address: str = "127.0.0.1") -> socket.socket:
    return socket.create_connection((address, port), timeout=10)


def read_head(sock: socket.socket) -> tuple[int, dict]:
    """The status code and headers of the server's answer."""
    buf = b""
    while b"\r\n\r\n" not in buf:
        chunk = sock.recv(4096)
        assert chunk, f"connection closed before an answer: {buf!r}"
        buf += chunk
    lines = buf.split(b"\r\n\r\n", 1)[0].decode("latin-1").split("\r\n")
    headers = dict(line.split(": ", 1) for line in lines[1:])
    return int(lines[0].split()[1]), {k.lower(): v for k, v in headers.items()}


def get(port: int, host: str | None, path: str = "/static/", address="127.0.0.1") -> int:
    """The status of a GET; with no Host, over HTTP/1.0 (tornado answers 400 to HTTP/1.1
    without one)."""
    with connect(port, address) as sock:
        if host is None:
            head = f"GET {path} HTTP/1.0\r\n"
        else:
            head = f"GET {path} HTTP/1.1\r\nHost: {host}\r\n"
        sock.sendall((head + "\r\n").encode())
        return read_head(sock)[0]


def upgrade(sock: socket.socket, host: str, origin: str | None) -> tuple[int, dict, bytes]:
    """A websocket handshake on ``/``: the answer's status, headers and the key sent."""
    key = base64.b64encode(os.urandom(16))
    head = (f"GET / HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key.decode()}\r\nSec-WebSocket-Version: 13\r\n"
            + (f"Origin: {origin}\r\n" if origin is not None else "") + "\r\n")
    sock.sendall(head.encode())
    status, headers = read_head(sock)
    return status, headers, key


def frame(payload: bytes, opcode: int = 0x1) -> bytes:
    """One masked client frame (RFC 6455 §5.2), payload under 64 KiB."""
    mask = os.urandom(4)
    n = len(payload)
    size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + n.to_bytes(2, "big")
    body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
    return bytes([0x80 | opcode]) + size + mask + body


def server_messages(sock: socket.socket):
    """The payloads of the server's websocket frames (unmasked), one by one."""
    def take(n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = sock.recv(n - len(data))
            assert chunk, "the server closed the websocket"
            data += chunk
        return data

    while True:
        n = take(2)[1] & 0x7F
        if n >= 126:
            n = int.from_bytes(take(2 if n == 126 else 8), "big")
        yield take(n)


def control(name: str, value) -> bytes:
    return frame(json.dumps({"type": "control", "name": name, "value": value}).encode())


# ----------------------------------------------------------------- the rule
@pytest.mark.parametrize("authority, host, ok", [
    ("127.0.0.1:7000", "127.0.0.1", True),
    ("LOCALHOST:7000", "127.0.0.1", True),
    (f"{EVIL}:7000", "127.0.0.1", False),  # DNS rebinding: a foreign name
    ("127.0.0.1:7001", "127.0.0.1", False),  # another port
    ("127.0.0.1", "127.0.0.1", False),  # no port: port 80 only
    ("127.0.0.1:07000", "127.0.0.1", False),
    ("localhost.:7000", "127.0.0.1", False),
    ("", "127.0.0.1", False),
    (None, "127.0.0.1", False),
    ("10.1.2.3:7000", "10.1.2.3", True),  # --viz-host 10.1.2.3
    ("10.1.2.4:7000", "10.1.2.3", False),
    ("10.1.2.4:7000", "0.0.0.0", True),  # --viz-host 0.0.0.0: any address, no name
    (f"{EVIL}:7000", "0.0.0.0", False),
    ("10.1.2.400:7000", "0.0.0.0", False),
])
def test_the_allowed_host_names_and_ports(authority, host, ok):
    assert allowed_authority(authority, host, 7000) is ok


def test_a_websocket_needs_an_http_origin_of_the_server_itself():
    def why(origin):
        return refusal("127.0.0.1:7000", origin, "127.0.0.1", 7000, websocket=True)

    assert why("http://127.0.0.1:7000") is None and why("http://localhost:7000") is None
    for origin in (None, "null", f"http://{EVIL}:7000", "https://127.0.0.1:7000",
                   "http://127.0.0.1:7001", "http://127.0.0.1:7000/x", "127.0.0.1:7000"):
        assert "Origin" in why(origin), origin
    # a page request needs no Origin (a navigation sends none), but the Host always
    assert refusal("127.0.0.1:7000", None, "127.0.0.1", 7000, websocket=False) is None
    assert "Host" in refusal(f"{EVIL}:7000", "http://127.0.0.1:7000", "127.0.0.1", 7000, True)


# ----------------------------------------------------------------- the --viz server
@pytest.mark.parametrize("bind", ["127.0.0.1", "127.0.0.2"])
def test_the_server_answers_403_to_a_foreign_host_on_page_and_websocket(bind):
    with start_server(host=bind) as srv:
        port = srv.web_port
        for host in (f"{EVIL}:{port}", f"127.0.0.1:{port + 1}", None):
            assert get(port, host, address=bind) == 403, host
            assert get(port, host, "/no/such/path", bind) == 403, host
        assert get(port, f"{bind}:{port}", address=bind) == 200
        assert get(port, f"localhost:{port}", "/no/such/path", bind) == 404
        with connect(port, bind) as sock:
            assert upgrade(sock, f"{EVIL}:{port}", f"http://{EVIL}:{port}")[0] == 403
        with connect(port, bind) as sock:
            assert upgrade(sock, f"{bind}:{port}", f"http://{EVIL}:{port}")[0] == 403
        with connect(port, bind) as sock:
            status, headers, key = upgrade(sock, f"{bind}:{port}", f"http://{bind}:{port}")
        assert status == 101
        accept = base64.b64encode(hashlib.sha1(key + WS_GUID).digest()).decode()
        assert headers["sec-websocket-accept"] == accept
        pid = srv.pid
    assert not _pid_alive(pid) and not [s for s in listening_sockets() if s[1] == port]


# ----------------------------------------------------------------- an --interactive run
def test_a_refused_handshake_moves_nothing_in_an_interactive_run(tmp_path):
    """Forged clients send a gain, a target and a push after their refused handshake; then a
    client with the right Host and Origin sends kp = 9 and leaves, which ends the run (its
    page closed). The run records that one command only."""
    out = tmp_path / "run"
    cmd = [sys.executable, str(TRACK), "--interactive", "--duration", "60", "--out", str(out),
           "--no-plot"]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    port = None
    try:
        line = proc.stdout.readline()
        found = re.search(r"http://127\.0\.0\.1:(\d+)/static/", line)
        assert found, (line, proc.stderr.read() if proc.poll() is not None else "")
        port = int(found.group(1))
        assert get(port, f"127.0.0.1:{port}") == 200 and get(port, f"{EVIL}:{port}") == 403
        forged = [(f"{EVIL}:{port}", f"http://{EVIL}:{port}"),  # a rebound page
                  (f"127.0.0.1:{port}", f"http://{EVIL}:{port}"),  # a foreign page
                  (f"127.0.0.1:{port}", None)]
        for host, origin in forged:
            with connect(port) as sock:
                assert upgrade(sock, host, origin)[0] == 403, (host, origin)
                sock.sendall(control("kp", 1.0) + control("target X [m]", 0.3)
                             + control("push", None))
                sock.shutdown(socket.SHUT_WR)
                while sock.recv(4096):  # the server has read them all and closed
                    pass
        with connect(port) as sock:
            assert upgrade(sock, f"localhost:{port}", f"http://localhost:{port}")[0] == 101
            # kp = 9 once the run shows a second time (its first is 0 s: it has stepped since);
            # then stay until it has sent 3 more (5 frames apart): by then it has polled the
            # message and counted this page (it does both every frame)
            shown = 0
            for data in server_messages(sock):
                if b"set_control_value" in data and b"time [s]" in data:
                    shown += 1
                    if shown == 2:
                        sock.sendall(control("kp", 9.0))
                    elif shown == 5:
                        break
            sock.sendall(frame(b"", opcode=0x8))
        assert proc.wait(90) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    summary = json.loads((out / "summary.json").read_text())
    record = summary["interactive"]
    assert record["stopped_by"] == "page closed"
    assert [(e["kind"], e["name"], e["value"]) for e in record["events"]] == [("gain", "kp", 9.0)]
    with np.load(out / "log.npz") as log:
        t, kp, f_ext, target = log["t"], log["kp"], log["f_ext"], log["target"]
    k = int(np.searchsorted(t, record["events"][0]["t"] - 1e-9))
    assert 0 < k < len(t) and np.all(kp[:k] == 4.0) and np.all(kp[k:] == 9.0)
    assert not np.any(f_ext)  # no push
    assert np.all(target == target[0])  # the target never moved
    assert not [s for s in listening_sockets() if s[1] == port]
