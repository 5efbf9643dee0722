"""Mesh URIs of a URDF and the files they name: found, never loaded.

Used by :func:`stack.robot.load_robot` (missing meshes), :mod:`stack.urdf_inspect` (the mesh
counts) and the tests.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path


def mesh_uris(urdf_xml: str) -> list[str]:
    """Every mesh ``filename`` of the URDF's visual and collision elements, in order."""
    root = ET.fromstring(urdf_xml)
    return [m.get("filename", "") for m in root.iter("mesh")]


def resolve_mesh_uri(uri: str, urdf_dir: Path, package_dirs: list[Path]) -> Path | None:
    """The file a mesh URI names, or None.

    ``package://pkg/rest`` is looked for as ``DIR/pkg/rest`` in each package directory (the
    directory that holds the package folder, as in ROS and Pinocchio), then as ``DIR/rest``;
    ``file://`` and plain paths are absolute or relative to the URDF's folder.
    """
    if uri.startswith("package://"):
        rest = uri[len("package://") :]
        _, _, inside = rest.partition("/")
        for directory in package_dirs:
            for candidate in (Path(directory) / rest, Path(directory) / inside):
                if candidate.is_file():
                    return candidate
        return None
    path = Path(uri[len("file://") :] if uri.startswith("file://") else uri)
    path = path if path.is_absolute() else urdf_dir / path
    return path if path.is_file() else None


def unresolved_meshes(urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]) -> list[str]:
    """The distinct mesh URIs that resolve to no file, in order of first appearance."""
    seen: dict[str, None] = {}
    for uri in mesh_uris(urdf_xml):
        if uri not in seen and resolve_mesh_uri(uri, urdf_dir, package_dirs) is None:
            seen[uri] = None
    return list(seen)
