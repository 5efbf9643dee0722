"""Fuzzing the loader and a short run with mutated URDFs (hypothesis): whatever the mutation,
track.py answers with exit status 0, 1 or 2, no traceback, at most three lines on stderr, and
writes nothing outside its --out folder.

The mutations, one to three per case, on the shipped 2-DOF arms and the catalogued UR5: an
attribute replaced by NaN, ±inf, a negative, empty, huge or non-numeric value; an element
dropped or duplicated; a link or joint name repeated. The cases are derived from a fixed seed
(``derandomize``), so CI runs the same ones every time, and no example database is written.
"""

import contextlib
import io
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stack.cli.track import main
from stack.model import catalogue

CASES = 300
ARMS = {
    "two_link": (catalogue.shipped_urdf_dir() / "two_link.urdf", []),
    "two_link_unit": (catalogue.shipped_urdf_dir() / "two_link_unit.urdf", []),
    "ur5": (
        catalogue.urdf_path(catalogue.arm_spec("ur5")),
        [str(d) for d in catalogue.package_dirs(catalogue.arm_spec("ur5"))],
    ),
}
TEXTS = {name: path.read_text() for name, (path, _) in ARMS.items()}
VALUES = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "-1e308",
    "1e308",
    "1e400",
    "",
    "0",
    "abc",
    "1 2",
    "nan nan nan",
    "1e308 1e308 1e308",
    "-0.5 0 0",
    " ",
    "0x10",
]


def _elements(root: ET.Element) -> list[ET.Element]:
    return list(root.iter())


@st.composite
def mutated_urdf(draw):
    arm = draw(st.sampled_from(sorted(ARMS)))
    root = ET.fromstring(TEXTS[arm])
    for _ in range(draw(st.integers(1, 3))):
        elements = _elements(root)
        kind = draw(st.sampled_from(["attribute", "attribute", "drop", "duplicate", "rename"]))
        element = draw(st.sampled_from(elements))
        if kind == "attribute" and element.attrib:
            key = draw(st.sampled_from(sorted(element.attrib)))
            element.set(key, draw(st.sampled_from(VALUES)))
        elif kind in ("drop", "duplicate") and element is not root:
            parent = next(p for p in elements if element in list(p))
            if kind == "drop":
                parent.remove(element)
            else:
                parent.append(ET.fromstring(ET.tostring(element)))
        elif kind == "rename":
            named = [e for e in elements if e.tag in ("link", "joint") and e.get("name")]
            if len(named) >= 2:
                target, source = draw(st.lists(st.sampled_from(named), min_size=2, max_size=2))
                target.set("name", source.get("name"))
    space = draw(st.sampled_from(["joint", "task"]))
    return arm, ET.tostring(root, encoding="unicode"), space


@pytest.fixture(scope="module")
def count():
    seen = {"cases": 0, "exits": {}}
    yield seen
    assert seen["cases"] >= CASES, seen  # the property ran on every case asked for


@settings(
    max_examples=CASES,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(case=mutated_urdf())
def test_a_mutated_urdf_gets_a_clean_answer(case, count):
    arm, text, space = case
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        urdf = folder / "arm.urdf"
        urdf.write_text(text)
        out = folder / "out"
        args = ["--robot", str(urdf), "--space", space, "--duration", "0.2",
                "--no-plot", "--quiet", "--out", str(out)]
        for package in ARMS[arm][1]:
            args += ["--package-dir", package]
        stderr, cwd = io.StringIO(), os.getcwd()
        os.chdir(folder)  # a file written relative to the working folder would show here
        try:
            with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
                code = main(args)  # an exception here is a traceback: the test fails
        finally:
            os.chdir(cwd)
        err = stderr.getvalue()
        assert code in (0, 1, 2), (code, err)
        assert "Traceback" not in err
        assert len(err.strip().splitlines()) <= 3, err
        written = sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))
        assert all(p == "arm.urdf" or p == "out" or p.startswith("out/") for p in written), written
        if code == 2:
            assert err.startswith("track.py: error: "), err
    count["cases"] += 1
    count["exits"][code] = count["exits"].get(code, 0) + 1
