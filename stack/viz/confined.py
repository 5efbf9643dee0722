"""Pinocchio's MeshcatVisualizer, reading a Collada texture only from inside the root of the
mesh that names it (the confinement rule of :mod:`stack.model.urdf_meshes`): the package's folder
for a ``package://`` mesh, the URDF's folder for a path.

A Collada file's ``<library_images><init_from>`` names image files, which the viewer inlines
as data URIs (into the page, for ``--html``). One that lies outside that root after ``..``
and symbolic links are resolved, or names no file, is dropped with one warning line
(:class:`TextureDropped`): the mesh is shown untextured, nothing outside is read.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

with warnings.catch_warnings():  # meshcat 0.3.2 imports zmq.eventloop.ioloop (deprecated)
    warnings.simplefilter("ignore", DeprecationWarning)
    from pinocchio.visualize import MeshcatVisualizer
    from pinocchio.visualize import meshcat_visualizer as _pin_meshcat

from stack.model.urdf_meshes import inside

COLLADA_IMAGES = "{http://www.collada.org/2005/11/COLLADASchema}library_images"


class TextureDropped(UserWarning):
    """A texture that was not read: outside the mesh roots, or no file."""


def texture_paths(dae_path: Path) -> list[str]:
    """The ``init_from`` texts of a Collada file's image library, as written."""
    images = ET.parse(dae_path).getroot().find(COLLADA_IMAGES)
    if images is None:
        return []
    return [e.text or "" for e in images.iter() if e.tag.endswith("init_from")]


def texture_file(text: str, dae_path: Path) -> Path:
    """The file Pinocchio's loader reads for an ``init_from`` text: the path as written,
    relative to the mesh's folder."""
    path = Path(text)
    return path if path.is_absolute() else dae_path.parent / path


def refused_textures(dae_path: Path, root: Path | None) -> dict[str, str]:
    """``init_from`` text → why it is not read, for the textures of ``dae_path`` that lie
    outside ``root`` (the mesh's root, resolved; None: every texture is outside), name no
    file, or are ``file:`` URIs (which Pinocchio's loader reads as relative paths)."""
    refused = {}
    for text in texture_paths(dae_path):
        path = texture_file(text, dae_path)
        if root is None or not inside(path, root):
            refused[text] = "outside the mesh's root"
        elif text.startswith("file:"):
            refused[text] = "a file: URI, which the viewer cannot read; write it as a path"
        elif not path.is_file():
            refused[text] = "no such file"
    return refused


class ConfinedVisualizer(MeshcatVisualizer):
    """MeshcatVisualizer whose Collada meshes inline only the textures inside their roots.

    roots : each mesh file's resolved path → its root (:attr:`stack.model.robot.Robot.mesh_roots`).
    """

    def __init__(self, *args, roots: dict[str, Path], **kwargs):
        super().__init__(*args, **kwargs)
        self.roots = dict(roots)

    def loadMeshFromFile(self, geometry_object):
        path = Path(geometry_object.meshPath)
        if path.suffix.lower() != ".dae":
            return super().loadMeshFromFile(geometry_object)
        root = self.roots.get(str(path.resolve()))
        refused = refused_textures(path, root)
        for text, why in refused.items():
            warnings.warn(
                f"texture {text!r} of {path.name} not inlined ({why}; allowed: {root})",
                TextureDropped,
                stacklevel=2,
            )
        # Pinocchio's loader skips (inlines as "") the images already in its cache argument
        return _pin_meshcat.DaeMeshGeometry(str(path), cache={Path(t) for t in refused})
