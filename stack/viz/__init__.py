"""Views of an arm and its runs, in Meshcat.

One job per submodule:

* :mod:`stack.viz.server`: a loopback-only Meshcat server in a child process
  (:func:`start_server`, :class:`MeshcatServer`) and the listening sockets read from ``/proc``
  (:func:`listening_sockets`).
* :mod:`stack.viz.window`: connections to a running server that time out (:func:`connect`,
  :func:`close_viewer`).
* :mod:`stack.viz.frames`: a run's checks and its animation frames (:func:`animation_frames`).
* :mod:`stack.viz.arm_view`: the arm in a scene (:class:`ArmView`, :func:`default_camera`).
* :mod:`stack.viz.html_page`: the offline HTML replay (:func:`write_html`, :class:`OfflineWindow`,
  :func:`remote_urls`).
* :mod:`stack.viz.replay`: a :class:`stack.output.log.RunLog` shown live or written as HTML.

The names below are imported from their submodule on first use, so ``import stack.viz`` stays
cheap (no meshcat, no zmq). The submodules import one another directly, never this package.
"""

from __future__ import annotations

import importlib

# public name → the module that defines it (imported on first use)
_LAZY = {
    "ArmView": "stack.viz.arm_view",
    "MeshcatServer": "stack.viz.server",
    "OfflineWindow": "stack.viz.html_page",
    "ViewerError": "stack.errors",
    "animation_frames": "stack.viz.frames",
    "close_viewer": "stack.viz.window",
    "connect": "stack.viz.window",
    "default_camera": "stack.viz.arm_view",
    "listening_sockets": "stack.viz.server",
    "remote_urls": "stack.viz.html_page",
    "start_server": "stack.viz.server",
    "write_html": "stack.viz.html_page",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'stack.viz' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
