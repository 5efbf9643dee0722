"""The one rule for reusing a compiled kernel: which file of build/kernel-cache/ is valid.

A full build of the kernels (CMakeLists.txt) keeps the installed extension in
``build/kernel-cache/<key>/`` with a ``manifest.json`` beside it: the digest of the kernel
sources and CMakeLists.txt (:func:`sources_digest`, which CMake asks for by running this file),
the file's name and the versions it was built with. A kept kernel is valid for a build when

- its manifest's digest is the digest of the sources being built (every kernel .cpp/.hpp by
  name and content, so an added or removed file counts, and CMakeLists.txt),
- it is built for this Python (the file name carries the ABI tag), and
- each of Pinocchio, ProxQP, crocoddyl and eiquadprog that the manifest names is either absent
  from the build environment or there at the same version (a rebuild against a newer one with
  ``--no-build-isolation`` then compiles).

The Pinocchio, ProxQP, crocoddyl and eiquadprog that will run it are not known at this point in
an isolated build; the kernels' import check (stack/controllers/kernels/__init__.py) refuses a
kernel built against another Pinocchio, ProxQP or crocoddyl, and the law runs its Python body
with a note (eiquadprog, a shared library, is found by the kernel's rpath). Standard library only:
the build backend (stack_backend.py) imports it before any build requirement is installed.
"""

from __future__ import annotations

import hashlib
import json
import sys
import sysconfig
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

KERNEL_DIR = Path("stack", "controllers", "kernels")
CACHE_DIR = Path("build", "kernel-cache")
MANIFEST = "manifest.json"
#: the manifest's version fields a build environment's package must match where installed
CHECKED_VERSIONS = {"pinocchio": "pin", "proxsuite": "proxsuite", "crocoddyl": "crocoddyl",
                    "eiquadprog": "eiquadprog"}


def sources_digest(root: Path) -> str:
    """SHA-256 over every kernel source and header (name and content) and CMakeLists.txt."""
    files = sorted([*(root / KERNEL_DIR).glob("*.cpp"), *(root / KERNEL_DIR).glob("*.hpp")])
    lines = [f"{f.name}={hashlib.sha256(f.read_bytes()).hexdigest()}" for f in files]
    cmakelists = hashlib.sha256((root / "CMakeLists.txt").read_bytes()).hexdigest()
    lines.append(f"CMakeLists.txt={cmakelists}")
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()


def kernel_file_name() -> str:
    """The extension's file name for this Python, as CMake names it (_laws.<SOABI>.so)."""
    return "_laws" + sysconfig.get_config_var("EXT_SUFFIX")


def _installed(distribution: str) -> str | None:
    try:
        return version(distribution)
    except PackageNotFoundError:
        return None


def valid_cached_kernel(root: Path) -> Path | None:
    """The kept kernel valid for building ``root`` now (newest first), or None."""
    digest, name = sources_digest(root), kernel_file_name()
    manifests = sorted((root / CACHE_DIR).glob(f"*/{MANIFEST}"),
                       key=lambda p: p.stat().st_mtime, reverse=True)
    for path in manifests:
        try:
            manifest = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        kernel = path.parent / name
        if manifest.get("sources") != digest or manifest.get("file") != name:
            continue
        if not kernel.is_file():
            continue
        if all(_installed(dist) in (None, manifest.get(field))
               for field, dist in CHECKED_VERSIONS.items()):
            return kernel
    return None


if __name__ == "__main__":  # CMakeLists.txt: `python kernel_cache.py digest <source dir>`
    if sys.argv[1:2] != ["digest"] or len(sys.argv) != 3:
        sys.exit("usage: kernel_cache.py digest SOURCE_DIR")
    print(sources_digest(Path(sys.argv[2])))
