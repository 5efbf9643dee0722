"""Mesh URIs of a URDF and the files they name: found, never loaded; and the confinement rule.

Confinement (:func:`resolve`, the one place the rule is written): every mesh URI has a *root*,
the one folder its file must lie in once ``..`` and symbolic links are resolved:

- ``package://NAME/rest``: the folder of package NAME, ``DIR/NAME`` for the first package
  directory DIR (``--package-dir``, then the catalogued roots) that holds a ``NAME/rest`` file
  (a package directory holds package folders, as in ROS and Pinocchio);
- a relative path, an absolute one or a ``file://`` URI: the URDF's own folder;
- a Collada texture: the root of the mesh that names it (:mod:`stack.viz.confined`).

:func:`stack.model.robot.load_robot` refuses a mesh whose file lies outside its root
(:class:`stack.errors.MeshOutsideRoots`); the geometry is built from :func:`confined_xml`,
whose mesh file names are the checked absolute paths (so that Pinocchio reads the files
checked, not others found on its own search path); the viewer drops a texture outside its
mesh's root (:func:`mesh_roots`, :mod:`stack.viz.confined`).

Used by :func:`stack.model.robot.load_robot` (missing and outside meshes),
:mod:`stack.model.urdf_inspect`
(the mesh counts) and the tests.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

PACKAGE = "package://"
NOT_NAMES = ("", ".", "..")  # what no package folder is called


@dataclass(frozen=True)
class MeshFile:
    """Where a mesh URI leads.

    path : the file it names, as found (before resolving), or None (no such file).
    root : the folder that file must lie in, resolved; None where the URI names no package
        folder found under the package directories.
    where : the root in words, for messages ("the folder of package 'pkg'", "the URDF's folder").
    """

    uri: str
    path: Path | None
    root: Path | None
    where: str

    @property
    def confined(self) -> bool:
        """Whether the file exists and lies inside the root, after ``..`` and links."""
        return self.path is not None and self.root is not None and inside(self.path, self.root)


def mesh_uris(urdf_xml: str) -> list[str]:
    """Every mesh ``filename`` of the URDF's visual and collision elements, in order."""
    root = ET.fromstring(urdf_xml)
    return [m.get("filename", "") for m in root.iter("mesh")]


def inside(path: str | Path, root: Path) -> bool:
    """Whether ``path``, once ``..`` and symbolic links are resolved, lies in ``root`` (a
    resolved folder)."""
    return Path(path).expanduser().resolve().is_relative_to(root)


def _package_folders(name: str, package_dirs: list[Path]) -> list[Path]:
    """The folders ``DIR/name`` of the package directories, in order, that exist."""
    if name in NOT_NAMES:
        return []
    return [Path(d) / name for d in package_dirs if (Path(d) / name).is_dir()]


def resolve(uri: str, urdf_dir: Path, package_dirs: list[Path]) -> MeshFile:
    """The file a mesh URI names and the root it must lie in (the module's rule)."""
    if uri.startswith(PACKAGE):
        name, _, rest = uri[len(PACKAGE) :].partition("/")
        where = f"the folder of package {name!r}"
        folders = _package_folders(name, package_dirs)
        for folder in folders:
            if (folder / rest).is_file():
                return MeshFile(uri, folder / rest, folder.resolve(), where)
        return MeshFile(uri, None, folders[0].resolve() if folders else None, where)
    path = Path(uri[len("file://") :] if uri.startswith("file://") else uri)
    path = path if path.is_absolute() else urdf_dir / path
    root = Path(urdf_dir).expanduser().resolve()
    return MeshFile(uri, path if path.is_file() else None, root, "the URDF's folder")


def resolve_mesh_uri(uri: str, urdf_dir: Path, package_dirs: list[Path]) -> Path | None:
    """The file a mesh URI names (inside its root or not, see :func:`outside_meshes`), or
    None."""
    return resolve(uri, urdf_dir, package_dirs).path


def unresolved_meshes(urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]) -> list[str]:
    """The distinct mesh URIs that resolve to no file, in order of first appearance."""
    seen: dict[str, None] = {}
    for uri in mesh_uris(urdf_xml):
        if uri not in seen and resolve_mesh_uri(uri, urdf_dir, package_dirs) is None:
            seen[uri] = None
    return list(seen)


def outside_meshes(urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]) -> list[MeshFile]:
    """The distinct mesh URIs whose file lies outside its root, in order."""
    out: dict[str, MeshFile] = {}
    for uri in mesh_uris(urdf_xml):
        found = resolve(uri, urdf_dir, package_dirs)
        if uri not in out and found.path is not None and not found.confined:
            out[uri] = found
    return list(out.values())


def mesh_roots(urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]) -> dict[str, Path]:
    """Each mesh file inside its root (resolved, as :func:`confined_xml` names it) → that
    root: the folder its Collada textures must lie in."""
    roots = {}
    for uri in mesh_uris(urdf_xml):
        found = resolve(uri, urdf_dir, package_dirs)
        if found.confined:
            roots[str(found.path.resolve())] = found.root
    return roots


def confined_xml(urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]) -> str:
    """The URDF with each mesh ``filename`` replaced by the absolute path of the file it names
    inside its root; a URI that names none there becomes a path that does not exist in the
    URDF's folder (building geometry from it fails, naming it)."""
    root = ET.fromstring(urdf_xml)
    for mesh in root.iter("mesh"):
        uri = mesh.get("filename", "")
        found = resolve(uri, urdf_dir, package_dirs)
        if found.confined:
            mesh.set("filename", str(found.path.resolve()))
        else:
            missing = Path(urdf_dir).expanduser().resolve() / f"(unresolved) {Path(uri).name}"
            mesh.set("filename", str(missing))
    return ET.tostring(root, encoding="unicode")
