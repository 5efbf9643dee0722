"""Pinocchio's MeshcatVisualizer, reading Collada textures only from inside the robot's
mesh roots (the confinement rule of :mod:`stack.urdf_meshes`).

A Collada file's ``<library_images><init_from>`` names image files, which the viewer inlines
as data URIs (into the page, for ``--html``). One that lies outside the roots after ``..``
and symbolic links are resolved, or names no file, is dropped with one warning line
(:class:`TextureDropped`): the mesh is shown untextured, nothing outside is read.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from urllib.parse import unquote, urlparse

with warnings.catch_warnings():  # meshcat 0.3.2 imports zmq.eventloop.ioloop (deprecated)
    warnings.simplefilter("ignore", DeprecationWarning)
    from pinocchio.visualize import MeshcatVisualizer
    from pinocchio.visualize import meshcat_visualizer as _pin_meshcat

from stack.urdf_meshes import inside

COLLADA_IMAGES = "{http://www.collada.org/2005/11/COLLADASchema}library_images"


class TextureDropped(UserWarning):
    """A texture that was not read: outside the mesh roots, or no file."""


def texture_paths(dae_path: Path) -> list[str]:
    """The ``init_from`` texts of a Collada file's image library, as written."""
    images = ET.parse(dae_path).getroot().find(COLLADA_IMAGES)
    if images is None:
        return []
    return [e.text or "" for e in images.iter() if e.tag.endswith("init_from")]


def _texture_file(text: str, dae_dir: Path) -> Path:
    """The file an ``init_from`` names: a path, or a ``file://`` URI, relative to the mesh."""
    if text.startswith("file:"):
        text = unquote(urlparse(text).path)
    path = Path(text)
    return path if path.is_absolute() else dae_dir / path


def refused_textures(dae_path: Path, roots: list[Path]) -> dict[str, str]:
    """``init_from`` text → why it is not read, for the textures of ``dae_path`` that lie
    outside ``roots`` or name no file."""
    refused = {}
    for text in texture_paths(dae_path):
        path = _texture_file(text, dae_path.parent)
        if not inside(path, roots):
            refused[text] = "outside the mesh folders"
        elif not path.is_file():
            refused[text] = "no such file"
    return refused


class ConfinedVisualizer(MeshcatVisualizer):
    """MeshcatVisualizer whose Collada meshes inline only the textures inside ``roots``."""

    def __init__(self, *args, roots: list[Path], **kwargs):
        super().__init__(*args, **kwargs)
        self.roots = list(roots)

    def loadMeshFromFile(self, geometry_object):
        path = Path(geometry_object.meshPath)
        if path.suffix.lower() != ".dae":
            return super().loadMeshFromFile(geometry_object)
        refused = refused_textures(path, self.roots)
        for text, why in refused.items():
            warnings.warn(
                f"texture {text!r} of {path.name} not inlined ({why}; allowed: "
                f"{', '.join(str(r) for r in self.roots)})",
                TextureDropped,
                stacklevel=2,
            )
        # Pinocchio's loader skips (inlines as "") the images already in its cache argument
        return _pin_meshcat.DaeMeshGeometry(str(path), cache={Path(t) for t in refused})
