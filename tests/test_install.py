"""The install without a working C++ compiler: it succeeds, says the kernels were not built,
and every law then runs its Python body with the same results.

The package is built as a wheel with CXX set to a compiler that cannot run (``/bin/false``)
and one that does not exist, installed into a folder of its own and run from there: the main
job's log equals this checkout's (compiled) run. The build runs without isolation (its one
build requirement, scikit-build-core, is in the test extra), so no download is needed.
"""

import json
import os
import subprocess
import sys
import zipfile
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _build_wheel(tmp: Path, cxx: str, **env_extra: str) -> tuple[Path, str]:
    env = {k: v for k, v in os.environ.items() if k != "STACK_KERNELS"}
    env.update(CXX=cxx, **env_extra)
    result = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
         "-v", "-w", str(tmp / "wheel"), "-C", f"build-dir={tmp / 'build'}"],
        capture_output=True, text=True, env=env, timeout=600,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    wheels = list((tmp / "wheel").glob("pin_urdf_stack-*.whl"))
    assert len(wheels) == 1
    return wheels[0], result.stdout + result.stderr


@pytest.fixture(scope="module")
def no_compiler_site(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("nocxx")
    wheel, output = _build_wheel(tmp, "/bin/false")  # a compiler that cannot run
    site = tmp / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(site),
                    str(wheel)], check=True, capture_output=True, timeout=300)
    return wheel, output, site


# runs a script or code with this checkout's editable install out of the way: its redirecting
# import finder removed and the installed copy first on the path
_ISOLATE = (
    "import runpy, sys; "
    "sys.meta_path[:] = [f for f in sys.meta_path if not type(f).__module__.startswith("
    "'_editable_skbc_')]; "
    "sys.path.insert(0, sys.argv.pop(1)); "
    "[sys.modules.pop(m) for m in list(sys.modules) if m == 'stack' or m.startswith('stack.')]; "
)


def _run_from(site: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("STACK_PURE_PYTHON", None)
    if args[0] == "-c":
        launcher = _ISOLATE + "exec(sys.argv.pop(1))"
    else:
        launcher = _ISOLATE + "sys.argv.pop(0); runpy.run_path(sys.argv[0], run_name='__main__')"
    return subprocess.run([sys.executable, "-c", launcher, str(site), *args[args[0] == "-c":]],
                          capture_output=True, text=True, env=env, cwd=site.parent, timeout=300)


def test_the_wheel_builds_without_a_compiler_and_says_so(no_compiler_site):
    wheel, output, _ = no_compiler_site
    lines = [line for line in output.splitlines() if "kernels were not built" in line
             or "compiled control-law" in line]
    assert lines, output[-2000:]
    assert "no working C++ compiler" in output
    names = zipfile.ZipFile(wheel).namelist()
    assert "stack/controllers/kernels/__init__.py" in names
    assert "stack/controllers/registry.py" in names
    assert "stack/urdf/two_link.urdf" in names  # the shipped arms are still installed
    assert not [n for n in names if n.endswith(".so")]


def test_a_missing_compiler_is_the_same(tmp_path):
    wheel, output = _build_wheel(tmp_path, "/nonexistent/g++")
    assert "no working C++ compiler" in output
    assert not [n for n in zipfile.ZipFile(wheel).namelist() if n.endswith(".so")]


def test_stack_kernels_0_installs_without_building_them_and_says_why(tmp_path):
    # the documented switch for a first try: a working compiler is there and is not used
    wheel, output = _build_wheel(tmp_path, os.environ.get("CXX", "c++"), STACK_KERNELS="0")
    assert "STACK_KERNELS=0: the compiled kernels are not built" in output
    names = zipfile.ZipFile(wheel).namelist()
    assert not [n for n in names if n.endswith(".so")]
    assert "stack/controllers/kernels/_no_kernels.py" in names
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(site),
                    str(wheel)], check=True, capture_output=True, timeout=300)
    probe = _run_from(site, "-c", (
        "import stack.controllers.kernels as k; from stack.controllers import make_controller; "
        "import stack; print(k.UNAVAILABLE); "
        "print(make_controller('computed-torque', stack.load_robot('two_link')).backend)"))
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.splitlines() == [
        "the compiled kernels were not built (installed with STACK_KERNELS=0); reinstall "
        "without it to build them: pip install -e .", "python"]


def test_without_the_kernels_every_law_runs_python_with_the_same_results(no_compiler_site,
                                                                          tmp_path):
    _, _, site = no_compiler_site
    probe = _run_from(site, "-c", (
        "import stack, stack.controllers.kernels as k; from stack.controllers import LAWS, "
        "make_controller; r = stack.load_robot('two_link'); "
        "print(stack.__file__); print(k.EXTENSION, k.UNAVAILABLE); "
        "print(sorted({make_controller(n, r).backend for n in LAWS}))"))
    assert probe.returncode == 0, probe.stderr
    where, extension, backends = probe.stdout.splitlines()
    assert where.startswith(str(site))  # the installed copy, not this checkout
    assert extension.startswith("None the compiled kernels are not built")
    assert backends == "['python']"

    out = tmp_path / "run"
    result = _run_from(site, str(ROOT / "scripts" / "track.py"), "--space", "task", "--no-plot",
                       "--out", str(out))
    assert result.returncode == 0, result.stderr
    header = result.stdout.splitlines()
    assert "OperationalSpace('two_link', kp=4, kd=4) [python]" in header[0]
    assert header[1] == ("backend: python, as the compiled kernels are not built (the install "
                         "found no working C++ compiler); with g++, reinstall to build them: "
                         "pip install -e .")

    from stack.controllers import kernels
    from stack.scenario import Scenario, run

    log, setup = run(Scenario())  # this checkout: its compiled kernel, where it has one
    assert setup.controller.backend == ("compiled" if kernels.EXTENSION is not None
                                        else "python")
    python_log = np.load(out / "log.npz")
    np.testing.assert_allclose(python_log["q"], log.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(python_log["tau"], log.tau, rtol=0, atol=1e-9)


def test_the_installed_kernels_are_the_build_cache_s():
    # a reinstall takes the kernel kept in build/kernel-cache/<key>/ (CMakeLists.txt) when its
    # source, toolchain and dependencies are unchanged: the file kept is the one installed
    from stack.controllers import kernels

    if kernels.EXTENSION is None:  # built without a compiler: nothing was compiled, or kept
        assert "not built" in kernels.UNAVAILABLE or "STACK_PURE_PYTHON" in kernels.UNAVAILABLE
        return
    installed = Path(kernels.EXTENSION.__file__)
    kept = list((ROOT / "build" / "kernel-cache").glob(f"*/{installed.name}"))
    assert any(k.read_bytes() == installed.read_bytes() for k in kept), (installed, kept)


# the build backend (build_backend/): the kernels' build requirements only when they compile
sys.path.insert(0, str(ROOT / "build_backend"))
import kernel_cache  # noqa: E402


def _source_tree(tmp: Path) -> Path:
    """A copy of what the rule reads: the kernel sources, CMakeLists.txt, pyproject.toml."""
    kernels = tmp / kernel_cache.KERNEL_DIR
    kernels.mkdir(parents=True)
    for f in [*(ROOT / kernel_cache.KERNEL_DIR).glob("*.?pp")]:
        (kernels / f.name).write_bytes(f.read_bytes())
    for name in ("CMakeLists.txt", "pyproject.toml"):
        (tmp / name).write_bytes((ROOT / name).read_bytes())
    return tmp


def _keep(root: Path, key: str, **manifest) -> Path:
    """A kept kernel (its file and manifest) as CMakeLists.txt writes them at a full build."""
    folder = root / kernel_cache.CACHE_DIR / key
    folder.mkdir(parents=True)
    kernel = folder / kernel_cache.kernel_file_name()
    kernel.write_bytes(b"\x7fELF kept")
    manifest = {"sources": kernel_cache.sources_digest(root), "file": kernel.name,
                "pinocchio": version("pin"), "proxsuite": version("proxsuite"),
                "crocoddyl": version("crocoddyl"), "eiquadprog": version("eiquadprog"),
                **manifest}
    (folder / kernel_cache.MANIFEST).write_text(json.dumps(manifest))
    return kernel


def test_a_kept_kernel_is_valid_for_exactly_the_sources_it_was_built_from(tmp_path):
    root = _source_tree(tmp_path)
    assert kernel_cache.valid_cached_kernel(root) is None  # nothing kept
    kernel = _keep(root, "a")
    assert kernel_cache.valid_cached_kernel(root) == kernel
    # another source digest, another Python's file, another Pinocchio, ProxQP or crocoddyl in
    # the build environment: not this one
    _keep(root, "b", sources="0" * 64)
    _keep(root, "c", file="_laws.cpython-39-x86_64-linux-gnu.so")
    _keep(root, "d", pinocchio="3.9.0")
    _keep(root, "e", proxsuite="0.1.0")
    _keep(root, "f", crocoddyl="3.0.0")
    assert kernel_cache.valid_cached_kernel(root) == kernel
    # a changed, an added or a removed source, or a changed CMakeLists.txt: none is valid
    for change in ("edit", "add", "remove", "cmake"):
        tree = _source_tree(tmp_path / change)
        _keep(tree, "a")
        kernels = tree / kernel_cache.KERNEL_DIR
        if change == "edit":
            (kernels / "joint.cpp").write_text((kernels / "joint.cpp").read_text() + "\n")
        elif change == "add":
            (kernels / "extra.hpp").write_text("#pragma once\n")
        elif change == "remove":
            (kernels / "projection.hpp").unlink()
        else:
            (tree / "CMakeLists.txt").write_text((tree / "CMakeLists.txt").read_text() + "\n")
        assert kernel_cache.valid_cached_kernel(tree) is None, change
    # a kept file without its manifest (or a manifest without its file) is not used
    (kernel.parent / kernel_cache.MANIFEST).unlink()
    assert kernel_cache.valid_cached_kernel(root) is None


def test_the_backend_asks_for_the_kernel_requirements_only_when_they_compile(tmp_path,
                                                                          monkeypatch):
    import stack_backend

    root = _source_tree(tmp_path)
    heavy = stack_backend.tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["stack"][
        "kernel-build-requires"]
    assert any(r.startswith("pin") for r in heavy)
    monkeypatch.chdir(root)
    monkeypatch.setattr(stack_backend, "ROOT", root)
    monkeypatch.delenv("STACK_KERNELS", raising=False)
    for hook in (stack_backend.get_requires_for_build_wheel,
                 stack_backend.get_requires_for_build_editable):
        assert set(heavy) <= set(hook())  # nothing kept: they compile
        monkeypatch.setenv("STACK_KERNELS", "0")
        assert not set(heavy) & set(hook())
        monkeypatch.delenv("STACK_KERNELS")
    kernel = _keep(root, "a")
    assert not set(heavy) & set(stack_backend.get_requires_for_build_editable())
    assert stack_backend._with_cached_kernel({"x": "1"}) == {
        "x": "1", "cmake.define.STACK_CACHED_KERNEL": str(kernel)}
    monkeypatch.setenv("STACK_KERNELS", "off")
    assert stack_backend._with_cached_kernel(None) is None


def test_the_kept_kernel_s_manifest_names_these_sources():
    # the digest CMake wrote (by running kernel_cache.py) is the one the backend computes
    from stack.controllers import kernels

    if kernels.EXTENSION is None:
        return
    installed = Path(kernels.EXTENSION.__file__)
    kept = [k for k in (ROOT / "build" / "kernel-cache").glob(f"*/{installed.name}")
            if k.read_bytes() == installed.read_bytes()]
    manifests = [json.loads((k.parent / kernel_cache.MANIFEST).read_text()) for k in kept]
    assert {m["sources"] for m in manifests} == {kernel_cache.sources_digest(ROOT)}
    assert {m["pinocchio"] for m in manifests} == {kernels.EXTENSION.PINOCCHIO_VERSION}
    assert kernel_cache.valid_cached_kernel(ROOT) in kept
