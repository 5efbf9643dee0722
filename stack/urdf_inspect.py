"""A URDF-level inspection with yourdfpy: what the XML says, before any model is built.

:func:`inspect_urdf` reports, in plain words,

* the joint types and how many joints move (``info``);
* mimic joints (``warning``): Pinocchio builds them here as independent joints;
* links moved by a joint that carry no mass: no ``<inertial>`` (or mass ≤ 0) on the link nor on
  any link fixed to it (``warning``); massless frames fixed to a massive link (``tool0``, …) are
  only counted (``info``);
* movable joints without an effort limit: no ``<limit>``, or effort missing, ≤ 0 or infinite
  (``warning``);
* mesh files: how many of the ``<mesh>`` URIs resolve (``info`` when all do, ``error`` naming
  the ones that do not; a URDF whose meshes all fail to resolve would otherwise show nothing).

Meshes are resolved with :func:`stack.urdf_meshes.resolve_mesh_uri`, never loaded; yourdfpy is
run without a scene graph and with its logging silenced.
"""

from __future__ import annotations

import io
import logging
import math
import warnings
from collections import Counter
from collections.abc import Iterable
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import yourdfpy

from stack.errors import RobotLoadError
from stack.findings import Finding
from stack.urdf_meshes import resolve_mesh_uri

FIXED_TYPES = ("fixed",)
MULTI_DOF_TYPES = ("floating", "planar")  # URDF <limit> does not apply to these
MAX_LISTED = 5


class Item(NamedTuple):
    """One finding with what it is about, so :func:`stack.model_check.check_model` can filter.

    rule : ``"joint_types"``, ``"mimic"``, ``"inertial"``, ``"frames"``, ``"effort"``,
        ``"meshes"`` or ``"parse"``.
    joint : the joint it is about ('' if none); for ``"inertial"`` the joint that moves the link.
    link : the link it is about ('' if none).
    """

    rule: str
    joint: str
    link: str
    finding: Finding


@contextmanager
def _quiet():
    """Silence yourdfpy's logger and Python warnings while parsing."""
    logger = logging.getLogger("yourdfpy")
    disabled = logger.disabled
    logger.disabled = True
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.disabled = disabled


def _listed(names: Iterable[str]) -> str:
    names = list(names)
    shown = ", ".join(repr(n) for n in names[:MAX_LISTED])
    return shown + (f" and {len(names) - MAX_LISTED} more" if len(names) > MAX_LISTED else "")


def _read(path_or_xml: str | Path) -> tuple[str, Path]:
    """(URDF text, folder relative mesh paths start from)."""
    if isinstance(path_or_xml, str) and path_or_xml.lstrip().startswith("<"):
        return path_or_xml, Path.cwd()
    path = Path(path_or_xml).expanduser()
    if not path.is_file():
        raise RobotLoadError(f"URDF file {str(path)!r} does not exist")
    return path.read_text(encoding="utf-8", errors="replace"), path.parent


def parse_urdf(urdf_xml: str) -> yourdfpy.URDF:
    """The yourdfpy model of a URDF text: no scene graph, no meshes loaded, nothing printed."""
    with _quiet():
        return yourdfpy.URDF.load(
            io.BytesIO(urdf_xml.encode("utf-8")),
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
        )


def _has_mass(link) -> bool:
    inertial = link.inertial
    return inertial is not None and inertial.mass is not None and inertial.mass > 0


def _joint_items(urdf: yourdfpy.URDF) -> list[Item]:
    robot = urdf.robot
    joints = robot.joints
    items: list[Item] = []
    types = Counter(j.type or "unknown" for j in joints)
    movable = sum(n for t, n in types.items() if t not in FIXED_TYPES)
    summary = ", ".join(f"{n} {t}" for t, n in sorted(types.items(), key=lambda tn: -tn[1]))
    items.append(
        Item(
            "joint_types",
            "",
            "",
            Finding(
                "info",
                f"{len(joints)} joints ({summary or 'none'}); {movable} of them move",
            ),
        )
    )
    names = {j.name for j in joints}
    for j in joints:
        if j.mimic is None:
            continue
        if j.mimic.joint not in names:
            message = (
                f"joint {j.name!r} mimics joint {j.mimic.joint!r}, which the URDF does not define"
            )
            items.append(Item("mimic", j.name, "", Finding("error", message)))
            continue
        message = (
            f"joint {j.name!r} mimics joint {j.mimic.joint!r} "
            f"(q = {j.mimic.multiplier:g}·q_{j.mimic.joint} + {j.mimic.offset:g}), but the model "
            "is built without mimic support, so here it is an independent joint: lock it or "
            "expect one degree of freedom more than the mechanism has"
        )
        items.append(Item("mimic", j.name, "", Finding("warning", message)))
    for j in joints:
        if j.type in FIXED_TYPES or j.type in MULTI_DOF_TYPES:
            continue
        limit = j.limit
        effort = None if limit is None else limit.effort
        if limit is None:
            message = (
                f"joint {j.name!r} has no <limit> element, so no effort limit: torques will "
                "not saturate"
            )
        elif effort is None or not effort > 0 or not math.isfinite(effort):
            message = f"joint {j.name!r} has no effort limit: torques will not saturate"
        else:
            continue
        items.append(Item("effort", j.name, "", Finding("warning", message)))
    return items


def _inertial_items(urdf: yourdfpy.URDF) -> list[Item]:
    """Moved links without mass: a warning per rigid body that has none, a count of frames."""
    robot = urdf.robot
    links = {link.name: link for link in robot.links}
    children: dict[str, list] = {}
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j)

    def fixed_group(name: str) -> list[str]:
        """``name`` and every link attached to it through fixed joints only."""
        group, stack = [], [name]
        while stack:
            link = stack.pop()
            group.append(link)
            stack += [j.child for j in children.get(link, ()) if j.type in FIXED_TYPES]
        return group

    items: list[Item] = []
    frames: list[str] = []
    for j in robot.joints:
        if j.type in FIXED_TYPES or j.child not in links:
            continue
        group = fixed_group(j.child)
        massless = [n for n in group if n in links and not _has_mass(links[n])]
        if len(massless) == len(group):
            link = links[j.child]
            what = "has no <inertial>" if link.inertial is None else "has zero mass"
            others = f" (nor do the links fixed to it: {_listed(group[1:])})" if group[1:] else ""
            message = (
                f"link {j.child!r}, moved by joint {j.name!r}, {what}{others}: the joint "
                "moves a massless body, which makes the mass matrix singular unless links "
                "further out carry mass"
            )
            items.append(Item("inertial", j.name, j.child, Finding("warning", message)))
        else:
            frames += massless
    if frames:
        message = (
            f"{len(frames)} moved link(s) without mass are fixed to links that have mass "
            f"(frames such as {_listed(frames)}): fine"
        )
        items.append(Item("frames", "", "", Finding("info", message)))
    return items


def _mesh_items(urdf: yourdfpy.URDF, urdf_dir: Path, package_dirs: list[Path]) -> list[Item]:
    counts = {"visual": [0, 0], "collision": [0, 0]}  # [resolved, total]
    unresolved: dict[str, None] = {}
    for link in urdf.robot.links:
        for kind, elements in (("visual", link.visuals), ("collision", link.collisions)):
            for element in elements:
                geometry = element.geometry
                mesh = None if geometry is None else geometry.mesh
                if mesh is None:
                    continue
                uri = mesh.filename or ""
                counts[kind][1] += 1
                if resolve_mesh_uri(uri, urdf_dir, package_dirs) is None:
                    unresolved[uri] = None
                else:
                    counts[kind][0] += 1
    resolved = counts["visual"][0] + counts["collision"][0]
    total = counts["visual"][1] + counts["collision"][1]
    split = ", ".join(f"{r} of {n} {kind}" for kind, (r, n) in counts.items() if n)
    if total == 0:
        finding = Finding("info", "the URDF names no mesh files (any geometry is primitives)")
    elif not unresolved:
        finding = Finding("info", f"all {total} mesh files resolve ({split})")
    else:
        where = ", ".join(str(d) for d in package_dirs) if package_dirs else "none given"
        lead = "none" if resolved == 0 else f"only {resolved}"
        finding = Finding(
            "error",
            f"{lead} of {total} mesh files resolve ({split}); {len(unresolved)} URI(s) resolve "
            f"to no file: {_listed(unresolved)}; package directories searched: {where} (give the "
            "folder that holds the package folder)",
        )
    return [Item("meshes", "", "", finding)]


def inspect_items(urdf_xml: str, urdf_dir: Path, package_dirs: Iterable[str | Path]) -> list[Item]:
    """Every inspection finding with its rule and subject (see :class:`Item`)."""
    dirs = [Path(d) for d in package_dirs]
    try:
        urdf = parse_urdf(urdf_xml)
    except Exception as exc:  # yourdfpy raises many kinds on malformed input
        message = f"yourdfpy cannot read the URDF ({type(exc).__name__}: {exc}); not inspected"
        return [Item("parse", "", "", Finding("warning", message))]
    return _joint_items(urdf) + _inertial_items(urdf) + _mesh_items(urdf, Path(urdf_dir), dirs)


def inspect_urdf(path_or_xml: str | Path, package_dirs: Iterable[str | Path] = ()) -> list[Finding]:
    """Inspect a URDF (a file path, or the XML text itself) and return its findings.

    Relative mesh paths start from the URDF's folder (the working directory for XML text);
    ``package://`` URIs are looked for in ``package_dirs``. Levels: ``info`` (a count),
    ``warning`` (the model will behave oddly) and ``error`` (something is missing).
    """
    urdf_xml, urdf_dir = _read(path_or_xml)
    return [item.finding for item in inspect_items(urdf_xml, urdf_dir, package_dirs)]
