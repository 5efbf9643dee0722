"""The package's PEP 517 build backend: scikit-build-core's, asking for the kernels' build
requirements only when the kernels are compiled.

pyproject.toml's ``[build-system].requires`` holds scikit-build-core alone; the heavy
requirements of a kernel build (Pinocchio, its Eigen and urdfdom headers, ProxQP, NumPy:
``[tool.stack].kernel-build-requires``) are added by ``get_requires_for_build_*`` only when
the kernels will be compiled, so an install with ``STACK_KERNELS=0``, or a reinstall that
takes the kernel kept in build/kernel-cache/ (kernel_cache.py says when one is valid), does
not install them into pip's isolated build environment. The build hooks then pass the kept
kernel to CMake (``-C cmake.define.STACK_CACHED_KERNEL=<file>``), which installs it before it
looks for Pinocchio.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

from scikit_build_core import build as _skbc
from scikit_build_core.build import *  # noqa: F403  (every other hook as scikit-build-core's)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from kernel_cache import valid_cached_kernel  # noqa: E402

if sys.version_info >= (3, 11):
    import tomllib
else:  # scikit-build-core requires tomli there
    import tomli as tomllib

ROOT = Path.cwd()  # PEP 517: hooks run in the source tree
_OFF = re.compile(r"^(0|OFF|off|NO|no|FALSE|false)$")  # as CMakeLists.txt reads STACK_KERNELS


def _kernels_off() -> bool:
    return bool(_OFF.match(os.environ.get("STACK_KERNELS", "")))


def _kernel_requires() -> list[str]:
    """What compiling the kernels needs in the build environment: none when they are not."""
    if _kernels_off() or valid_cached_kernel(ROOT) is not None:
        return []
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return list(pyproject["tool"]["stack"]["kernel-build-requires"])


def _with_cached_kernel(config_settings: dict | None) -> dict | None:
    """``config_settings`` plus the kept kernel for CMake to install, when one is valid."""
    kernel = None if _kernels_off() else valid_cached_kernel(ROOT)
    if kernel is None:
        return config_settings
    return {**(config_settings or {}), "cmake.define.STACK_CACHED_KERNEL": str(kernel)}


def get_requires_for_build_wheel(config_settings=None):
    return [*_skbc.get_requires_for_build_wheel(config_settings), *_kernel_requires()]


def get_requires_for_build_editable(config_settings=None):
    return [*_skbc.get_requires_for_build_editable(config_settings), *_kernel_requires()]


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    return _skbc.build_wheel(wheel_directory, _with_cached_kernel(config_settings),
                             metadata_directory)


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    return _skbc.build_editable(wheel_directory, _with_cached_kernel(config_settings),
                                metadata_directory)
