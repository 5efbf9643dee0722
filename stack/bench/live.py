"""Bench rows of ``track.py --interactive``: a slider's latency to the page and the real-time
factor of a session, measured with a real page (Debian's Chromium driven by Playwright).

:func:`interactive_figures` runs one session of the shipped 2-link arm for ``duration`` [s]
with a page on it. Latency: in the page, a target slider is moved (dat.GUI's ``setValue``, as
a drag does) and the page counts the time (``performance.now()``) until the end-effector
marker's node has first moved :data:`MOVED` towards the new target, checked at every
animation frame (the arm is at rest before each move); that is the whole path — the
page's websocket, the server, the run's next frame poll, its control steps and the frame sent
back. The real-time factor and the late periods and frames are the session's own record
(summary.json's ``interactive``). Needs ``/usr/bin/chromium`` and ``playwright``
(``bash .ci/install-browser``); without them the rows say so.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CHROMIUM = "/usr/bin/chromium"
LATENCY_TARGET = 0.100  # [s]
RTF_TARGET = (0.98, 1.02)

MOVED = 1e-4  # [m]: the end effector has moved when it is this much nearer the new target
JS_LATENCY = """([x, moved]) => new Promise(resolve => {
  const node = viewer.scene_tree.children['meshcat'].children['arm_ee'].object;
  const x0 = node.matrix.elements[12], toward = Math.sign(x - x0);
  const t0 = performance.now();
  viewer.gui_controllers['target X [m]'].setValue(x);
  const poll = () => {
    if ((node.matrix.elements[12] - x0) * toward > moved) resolve(performance.now() - t0);
    else if (performance.now() - t0 > 5000) resolve(null);
    else requestAnimationFrame(poll);
  };
  requestAnimationFrame(poll);
})"""


def interactive_figures(duration: float = 30.0, moves: int = 12) -> dict:
    """{latency_ms: median, min, max over ``moves`` slider moves; real_time_factor,
    late_periods, late_frames of the ``duration`` [s] session}, or {"skipped": why}."""
    if not os.access(CHROMIUM, os.X_OK):
        return {"skipped": f"needs {CHROMIUM} (bash .ci/install-browser)"}
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return {"skipped": "needs the playwright package (bash .ci/install-browser)"}
    root = Path(__file__).resolve().parents[2]
    out = Path(tempfile.mkdtemp(prefix="bench-interactive-")) / "run"
    cmd = [sys.executable, str(root / "scripts" / "track.py"), "--interactive", "--duration",
           f"{duration:g}", "--out", str(out), "--no-plot"]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, cwd=root)
    latencies = []
    try:
        url = re.search(r"(http://\S+)", proc.stdout.readline()).group(1)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                                         args=["--no-sandbox", "--enable-unsafe-swiftshader",
                                               "--disable-gpu"])
            page = browser.new_page(viewport={"width": 800, "height": 600})
            page.goto(url)
            page.wait_for_function("() => window.viewer && viewer.gui_controllers && "
                                   "viewer.gui_controllers['target X [m]']", timeout=20_000)
            time.sleep(1.0)
            x0 = page.evaluate("() => viewer.gui_controllers['target X [m]'].getValue()")
            for i in range(moves):
                ms = page.evaluate(JS_LATENCY, [x0 + (0.02 if i % 2 == 0 else 0.0), MOVED])
                if ms is not None:
                    latencies.append(ms / 1e3)
                time.sleep(2.0)  # at rest again (within MOVED) before the next move
            proc.wait(duration + 60.0)  # the session ends at its duration, page still open
            browser.close()
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(30)
    record = json.loads((out / "summary.json").read_text())["interactive"]
    lat = np.array(latencies) if latencies else np.array([np.nan])
    return {"duration": duration, "moves": moves, "moved": len(latencies),
            "latency_median_s": float(np.median(lat)), "latency_min_s": float(lat.min()),
            "latency_max_s": float(lat.max()), "real_time_factor": record["real_time_factor"],
            "late_periods": record["late_periods"], "late_frames": record["late_frames"],
            "frames": record["frames"], "steps": round(record["simulated_time"] / 0.01)}


def format_live(r: dict) -> list[str]:
    lines = ["", "interactive session (2-link arm, a page in headless Chromium on this machine)"]
    if "skipped" in r:
        return lines + [f"skipped: {r['skipped']}"]
    ok_latency = r["latency_median_s"] <= LATENCY_TARGET
    ok_rtf = RTF_TARGET[0] <= r["real_time_factor"] <= RTF_TARGET[1]
    lines.append(f"slider → first motion in the page [ms]: median "
                 f"{r['latency_median_s'] * 1e3:.0f} (min {r['latency_min_s'] * 1e3:.0f}, max "
                 f"{r['latency_max_s'] * 1e3:.0f}) over {r['moved']} moves; target ≤ "
                 f"{LATENCY_TARGET * 1e3:.0f} ms: {'met' if ok_latency else 'missed'}")
    lines.append(f"real-time factor over {r['duration']:g} s: {r['real_time_factor']:.4f} "
                 f"(target {RTF_TARGET[0]:g}..{RTF_TARGET[1]:g}: {'met' if ok_rtf else 'missed'}"
                 f"); late control periods {r['late_periods']} of {r['steps']}, late frames "
                 f"{r['late_frames']} of {r['frames']}")
    return lines
