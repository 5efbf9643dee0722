"""A URDF-level inspection: what the XML says, before any model is built.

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

The URDF is read with the standard library's XML parser (the few elements these rules need:
joints with their type, parent, child, mimic and limit; links with their mass and mesh files),
so a load pays no mesh library's import. Meshes are resolved with
:func:`stack.model.urdf_meshes.resolve_mesh_uri`, never loaded.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

from stack.errors import RobotLoadError
from stack.model.findings import Finding
from stack.model.urdf_meshes import resolve_mesh_uri

FIXED_TYPES = ("fixed",)
MULTI_DOF_TYPES = ("floating", "planar")  # URDF <limit> does not apply to these
MAX_LISTED = 5


class Item(NamedTuple):
    """One finding with what it is about, so :func:`stack.model.check.check_model` can filter.

    rule : ``"joint_types"``, ``"mimic"``, ``"inertial"``, ``"frames"``, ``"effort"``,
        ``"meshes"`` or ``"parse"``.
    joint : the joint it is about ('' if none); for ``"inertial"`` the joint that moves the link.
    link : the link it is about ('' if none).
    """

    rule: str
    joint: str
    link: str
    finding: Finding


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


class Mimic(NamedTuple):
    joint: str
    multiplier: float
    offset: float


class Joint(NamedTuple):
    name: str
    type: str
    parent: str
    child: str
    mimic: Mimic | None
    effort: float | None  # None: no <limit>; nan: a <limit> without a usable effort


class Link(NamedTuple):
    name: str
    has_inertial: bool
    mass: float | None
    meshes: dict  # "visual" / "collision" → the filenames of its <mesh> elements


class Urdf(NamedTuple):
    joints: list
    links: list


class UnreadableUrdf(ValueError):
    """A URDF whose structure these rules cannot read (the message says what is missing)."""


def _number(element, attribute: str, default: float | None) -> float | None:
    text = None if element is None else element.get(attribute)
    if text is None:
        return default
    try:
        return float(text)
    except ValueError:
        return math.nan


def parse_urdf(urdf_xml: str) -> Urdf:
    """The joints and links of a URDF text, as far as these rules need them."""
    try:
        root = ET.fromstring(urdf_xml)
    except ET.ParseError as exc:
        raise UnreadableUrdf(f"not well-formed XML: {exc}") from None
    joints = []
    for j in root.findall("joint"):
        name = j.get("name", "")
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise UnreadableUrdf(f"joint {name!r} has no <parent link> or <child link>")
        mimic, limit = j.find("mimic"), j.find("limit")
        joints.append(Joint(
            name, j.get("type", "unknown"), parent.get("link"), child.get("link"),
            None if mimic is None else Mimic(mimic.get("joint", ""),
                                             _number(mimic, "multiplier", 1.0),
                                             _number(mimic, "offset", 0.0)),
            None if limit is None else _number(limit, "effort", math.nan),
        ))
    links = []
    for link in root.findall("link"):
        inertial = link.find("inertial")
        mass = None if inertial is None else _number(inertial.find("mass"), "value", None)
        meshes = {kind: [m.get("filename", "") for element in link.findall(kind)
                         for m in element.iter("mesh")] for kind in ("visual", "collision")}
        links.append(Link(link.get("name", ""), inertial is not None, mass, meshes))
    return Urdf(joints, links)


def _has_mass(link: Link) -> bool:
    return link.mass is not None and link.mass > 0


def _joint_items(urdf: Urdf) -> list[Item]:
    joints = urdf.joints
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
        effort = j.effort
        if effort is None:
            message = (
                f"joint {j.name!r} has no <limit> element, so no effort limit: torques will "
                "not saturate"
            )
        elif not effort > 0 or not math.isfinite(effort):
            message = f"joint {j.name!r} has no effort limit: torques will not saturate"
        else:
            continue
        items.append(Item("effort", j.name, "", Finding("warning", message)))
    return items


def _inertial_items(urdf: Urdf) -> list[Item]:
    """Moved links without mass: a warning per rigid body that has none, a count of frames."""
    links = {link.name: link for link in urdf.links}
    children: dict[str, list] = {}
    for j in urdf.joints:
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
    for j in urdf.joints:
        if j.type in FIXED_TYPES or j.child not in links:
            continue
        group = fixed_group(j.child)
        massless = [n for n in group if n in links and not _has_mass(links[n])]
        if len(massless) == len(group):
            link = links[j.child]
            what = "has no <inertial>" if not link.has_inertial else "has zero mass"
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


def _mesh_items(urdf: Urdf, urdf_dir: Path, package_dirs: list[Path]) -> list[Item]:
    counts = {"visual": [0, 0], "collision": [0, 0]}  # [resolved, total]
    unresolved: dict[str, None] = {}
    for link in urdf.links:
        for kind, uris in link.meshes.items():
            for uri in uris:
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
    except UnreadableUrdf as exc:
        message = f"cannot read the URDF's structure ({exc}); not inspected"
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
