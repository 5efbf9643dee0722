"""The manual's figures (``docs/img/``): each one, the command that makes it, and its remaking.

``python scripts/figures.py [NAME ...]`` reruns the commands and writes the figures into
``docs/img/`` (``--list`` prints the table, ``--out DIR`` writes elsewhere). A plot is copied
from the folder of the run that drew it; a browser picture is a screenshot of the page the
command writes (``--html``) or serves (``--interactive``), taken in Debian's headless Chromium
by Playwright, as the browser tests do (``.ci/install-browser`` installs both).
"""

from __future__ import annotations

import argparse
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
IMG = ROOT / "docs" / "img"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--disable-gpu",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
SETTLE_S = 4.0  # a page's time to load its meshes and play before the screenshot [s]


@dataclass(frozen=True)
class Figure:
    """One picture of the manual: the script and arguments that make it, and what to keep.

    ``source`` is the file the command writes in its ``--out`` folder (a plot), ``"html"`` for a
    screenshot of the ``--html`` page it writes, or ``"interactive"`` for one of the page it
    serves; ``size`` the browser's viewport [px] for a screenshot. An ``--html`` page can be
    shot at the animation time ``at`` [s] (paused there) from ``camera``, a (position, target)
    pair of world points [m]; without them it plays for :data:`SETTLE_S` in its own view."""

    name: str
    script: str
    args: tuple[str, ...]
    source: str
    size: tuple[int, int] = (900, 600)
    runs: tuple[tuple[str, tuple[str, ...]], ...] = ()  # source "compare": (label, extra args)
    at: float | None = None
    camera: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    def command(self) -> str:
        if self.source == "compare":  # one run per law: the shared arguments, then its own
            return "; ".join(shlex.join(["python", f"scripts/{self.script}", *self.args, *a])
                             for _, a in self.runs)
        return shlex.join(["python", f"scripts/{self.script}", *self.args])


FIGURES = (
    Figure("task_path.png", "track.py", ("--space", "task"), "task_path.png"),
    Figure("toppra_ur5_torques.png", "track.py", (
        "--robot", "ur5", "--space", "joint", "--dt", "0.002", "--duration", "3",
        "--trajectory", "waypoints", "--waypoints",
        "0,-1.2,1.6,-1.9,-1.57,0;0.6,-1,1.2,-1.5,-1.2,0.4;-0.4,-1.5,1.9,-2.2,-1.9,-0.4;"
        "0,-1.2,1.6,-1.9,-1.57,0"), "torques.png"),
    Figure("limits_panda_joint.png", "track.py",
           ("--preset", "limits-panda-joint", "--duration", "4"), "joints.png"),
    Figure("sweep_heatmap.png", "sweep.py", (
        "--space", "joint", "--grid", "kp=1:400:8", "--grid", "kd=1:60:8", "--dt", "0.05",
        "--torque-limit", "none", "--duration", "10"), "heatmap.png"),
    Figure("two_browser.png", "track.py", ("--space", "task", "--no-plot", "--html",
                                           "page.html"), "html"),
    Figure("ur5_browser.png", "track.py", ("--robot", "ur5", "--space", "task", "--no-plot",
                                           "--html", "page.html"), "html"),
    Figure("interactive.png", "track.py", ("--interactive", "--no-plot", "--duration", "60"),
           "interactive", size=(1100, 640)),
    # the fast Panda circle (r 5 cm, ω 14 rad/s, limits at 0.35×) by three laws, 3 s each
    Figure("mpc_fast_circle.png", "track.py", ("--preset", "mpc-fast-circle", "--no-plot"),
           "compare", runs=(
        ("mpc (CSQP), every limit kept", ()),
        ("qp-inverse-dynamics", ("--controller", "qp-inverse-dynamics")),
        ("operational space, torques clipped", ("--controller", "operational-space")))),
    # the Panda's circle past the sphere, paused at its closest approach (9.74 mm at 2.76 s)
    Figure("obstacle_panda.png", "track.py", (
        "--preset", "obstacle-panda-circle", "--controller", "qp-inverse-dynamics", "--no-plot",
        "--html", "page.html"), "html", at=2.76, camera=((0.72, 0.31, 0.56), (0.3, 0.1, 0.43))),
)
BY_NAME = {f.name: f for f in FIGURES}


def _browser(size: tuple[int, int]):
    """(playwright, a page of a fresh headless Chromium) with the viewport ``size`` [px]."""
    from playwright.sync_api import sync_playwright

    pw = sync_playwright().start()
    browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
    page = browser.new_page(viewport={"width": size[0], "height": size[1]})
    return pw, browser, page


def _three(p) -> list[float]:
    """A world point (x, y, z) [m] in three.js's y-up frame: (x, z, −y)."""
    return [float(p[0]), float(p[2]), float(-p[1])]


def _screenshot(url: str, size: tuple[int, int], dest: Path, figure: Figure | None = None
                ) -> None:
    pw, browser, page = _browser(size)
    try:
        page.goto(url)
        if figure is not None and (figure.at is not None or figure.camera is not None):
            page.wait_for_function("window.meshcat_commands_loaded > 0", timeout=120_000)
            js = []
            if figure.at is not None:
                js.append(f"viewer.animator.pause(); viewer.animator.seek({figure.at!r});")
            if figure.camera is not None:
                (px, py, pz), (cx, cy, cz) = (_three(p) for p in figure.camera)
                js.append(f"viewer.controls.target.set({cx!r}, {cy!r}, {cz!r}); "
                          f"viewer.camera.position.set({px!r}, {py!r}, {pz!r}); "
                          "viewer.controls.update();")
            page.evaluate("() => { " + " ".join(js) + " viewer.set_dirty(); }")
        time.sleep(SETTLE_S)
        page.screenshot(path=str(dest), timeout=120_000)  # software WebGL: a frame can be slow
    finally:
        browser.close()
        pw.stop()


def _interactive(figure: Figure, out: Path, dest: Path) -> None:
    cmd = [sys.executable, str(ROOT / "scripts" / figure.script), *figure.args, "--out",
           str(out)]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        found = re.search(r"(http://\S+)", proc.stdout.readline())
        if not found:
            raise RuntimeError(f"no URL printed: {proc.stderr.read()}")
        _screenshot(found.group(1), figure.size, dest)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _compare(figure: Figure, out: Path, dest: Path) -> Path:
    """Each run of a comparison in its own folder, then their task errors on one plot."""
    import json

    import numpy as np

    from stack.plots import plot_comparison

    series = []
    for i, (label, extra) in enumerate(figure.runs):
        folder = out.parent / f"run{i}"
        cmd = [sys.executable, str(ROOT / "scripts" / figure.script), *figure.args, *extra,
               "--out", str(folder), "--quiet"]
        done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{shlex.join(cmd)} exited {done.returncode}: {done.stderr}")
        with np.load(folder / "log.npz") as log:
            t, error = log["t"], np.linalg.norm(log["x_ref"] - log["x"], axis=1)
        rms = json.loads((folder / "summary.json").read_text())["metrics"]["task"]["rms"]
        series.append((f"{label}: RMS {rms * 1e3:.3g} mm", t, error))
    return plot_comparison(series, dest, "Panda circle r 5 cm, ω 14 rad/s, limits 0.35×")


def make(figure: Figure, dest_dir: Path) -> Path:
    """Run the figure's command in a scratch folder and write the figure to ``dest_dir``."""
    dest = dest_dir / figure.name
    with tempfile.TemporaryDirectory(prefix="stack-figure-") as scratch:
        out = Path(scratch) / "run"
        if figure.source == "interactive":
            _interactive(figure, out, dest)
            return dest
        cmd = [sys.executable, str(ROOT / "scripts" / figure.script), *figure.args, "--out",
               str(out)]
        if figure.script == "track.py":
            cmd.append("--quiet")
        done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{figure.command()} exited {done.returncode}: {done.stderr}")
        if figure.source == "compare":
            return _compare(figure, out, dest)
        if figure.source == "html":
            _screenshot((out / "page.html").as_uri(), figure.size, dest, figure)
        else:
            shutil.copyfile(out / figure.source, dest)
    return dest


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="figures.py", description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"figures to make (default: all): {', '.join(BY_NAME)}")
    parser.add_argument("--out", type=Path, default=IMG, help="folder to write them in")
    parser.add_argument("--list", action="store_true", help="print each figure's command")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in BY_NAME]
    if unknown:
        parser.error(f"unknown figure {unknown[0]!r}; valid: {', '.join(BY_NAME)}")
    chosen = [BY_NAME[n] for n in args.names] or list(FIGURES)
    if args.list:
        for f in chosen:
            print(f"{f.name}: {f.command()}")
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    for f in chosen:
        print(f"{make(f, args.out)}  ({f.command()})")
    return 0
