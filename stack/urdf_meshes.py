"""Mesh URIs of a URDF and the files they name: found, never loaded; and the confinement rule.

Confinement: a run reads a mesh or a texture file only from inside the folders the user gave
(``--package-dir``), the URDF's own folder and the catalogued package roots
(:func:`allowed_roots`), judged after ``..`` and symbolic links are resolved (:func:`inside`).
:func:`stack.robot.load_robot` refuses a mesh URI that resolves elsewhere; the geometry is
built from :func:`confined_xml`, whose mesh file names are the checked absolute paths (so that
Pinocchio reads the files checked, not others found on its own search path); the viewer drops
a texture outside them (:mod:`stack.viz.arm_view`).

Used by :func:`stack.robot.load_robot` (missing and outside meshes), :mod:`stack.urdf_inspect`
(the mesh counts) and the tests.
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


def allowed_roots(urdf_dir: Path, package_dirs: list[Path]) -> list[Path]:
    """The folders mesh and texture files may be read from, resolved (symbolic links followed),
    without repeats: the package directories, then the URDF's folder."""
    roots: dict[Path, None] = {}
    for folder in (*package_dirs, urdf_dir):
        roots[Path(folder).expanduser().resolve()] = None
    return list(roots)


def inside(path: str | Path, roots: list[Path]) -> bool:
    """Whether ``path``, once ``..`` and symbolic links are resolved, lies in one of ``roots``
    (resolved folders, see :func:`allowed_roots`)."""
    real = Path(path).expanduser().resolve()
    return any(real.is_relative_to(root) for root in roots)


def outside_meshes(urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]) -> dict[str, Path]:
    """The distinct mesh URIs whose file lies outside :func:`allowed_roots`, with that file."""
    roots = allowed_roots(urdf_dir, package_dirs)
    out: dict[str, Path] = {}
    for uri in mesh_uris(urdf_xml):
        path = resolve_mesh_uri(uri, urdf_dir, package_dirs)
        if uri not in out and path is not None and not inside(path, roots):
            out[uri] = path.resolve()
    return out


def confined_xml(urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]) -> str:
    """The URDF with each mesh ``filename`` replaced by the absolute path of the file it names
    inside :func:`allowed_roots`; a URI that names none there becomes a path that does not
    exist in the URDF's folder (building geometry from it fails, naming it)."""
    roots = allowed_roots(urdf_dir, package_dirs)
    root = ET.fromstring(urdf_xml)
    for mesh in root.iter("mesh"):
        uri = mesh.get("filename", "")
        path = resolve_mesh_uri(uri, urdf_dir, package_dirs)
        if path is not None and inside(path, roots):
            mesh.set("filename", str(path.resolve()))
        else:
            mesh.set("filename", str(roots[-1] / f"(unresolved) {Path(uri).name}"))
    return ET.tostring(root, encoding="unicode")
