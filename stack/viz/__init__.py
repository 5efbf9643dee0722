"""Views of an arm and its runs.

:mod:`stack.viz.meshcat_view` holds the Meshcat parts: a loopback-only server
(:func:`start_server`, :func:`connect`), the live :class:`ArmView` and the offline HTML replay
(:func:`write_html`). They are imported on first use, so ``import stack.viz`` stays cheap.
"""

from __future__ import annotations

_MESHCAT_NAMES = {
    "ArmView",
    "MeshcatServer",
    "OfflineWindow",
    "ViewerError",
    "animation_frames",
    "close_viewer",
    "connect",
    "default_camera",
    "listening_sockets",
    "remote_urls",
    "start_server",
    "write_html",
}

__all__ = sorted(_MESHCAT_NAMES)


def __getattr__(name: str):
    if name in _MESHCAT_NAMES:
        from stack.viz import meshcat_view

        return getattr(meshcat_view, name)
    raise AttributeError(f"module 'stack.viz' has no attribute {name!r}")
