"""URDF or catalogue name → :class:`Robot`: a Pinocchio model with its frames, limits and dynamics.

All rigid-body quantities come from Pinocchio (CRBA, RNEA, ABA, generalised gravity, frame
placements); nothing is re-derived here. World convention: z up, gravity −z, 9.81 m/s².
"""

from __future__ import annotations

import contextlib
import copy
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from stack._checks import as_vector
from stack._memory import size, too_big
from stack.errors import (
    FrameNotFound,
    MeshNotFound,
    MeshOutsideRoots,
    RobotLoadError,
    UnknownName,
)
from stack.model import catalogue
from stack.model._pin import mass_matrix
from stack.model.check import check_model, require_finite
from stack.model.findings import Finding
from stack.model.joint_axes import planar_axis
from stack.model.urdf_meshes import confined_xml, mesh_roots, outside_meshes, unresolved_meshes
from stack.model.urdf_validate import validate_urdf

GRAVITY = np.array([0.0, 0.0, -9.81])  # [m/s^2], world frame
# Pinocchio's Data grows as nv³ (measured on chains: about 61·nv³ bytes, 0.5 GB at nv = 200,
# 4 GB at 400), and a run makes several (the robot's, the controller's, the plant's, ...)
DATA_BYTES_PER_NV3 = 61
DATAS_PER_RUN = 8


class Robot:
    """A rigid-body model of an arm and the frame it controls.

    Parameters are set by :func:`load_robot`; a Robot is otherwise a thin, read-mostly wrapper:
    ``model`` is Pinocchio's model (shared with anything built from this Robot) and ``data`` a
    work buffer for this object's own methods. Controllers and plants create their own data.

    Attributes
    ----------
    name : catalogue name or the URDF's file stem.
    model : pin.Model, reduced by any locked joints.
    ee_frame : name of the end-effector frame; ``ee_frame_id`` its index.
    task_kind : ``"planar"`` or ``"position"``: the default task space for this arm.
    home : a default configuration [rad].
    findings : the model check's findings (:mod:`stack.model.check`).
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        name: str,
        urdf_path: Path,
        urdf_xml: str,
        ee_frame: str,
        task_kind: str,
        home: np.ndarray,
        package_dirs: list[Path],
        findings: list[Finding],
        full_model: pin.Model,
        locked_joint_ids: list[int],
        q_locked: np.ndarray,
    ):
        self.model = model
        self.data = model.createData()
        self.name = name
        self.urdf_path = urdf_path
        self.urdf_xml = urdf_xml
        self.task_kind = task_kind
        self.package_dirs = package_dirs
        self.findings = findings
        self._full_model = full_model
        self._locked_joint_ids = locked_joint_ids
        self._q_locked = q_locked
        self._visual_model: pin.GeometryModel | None = None
        self.ee_frame_id = self.frame_id(ee_frame)
        self.ee_frame = ee_frame
        self.home = self.check_q(home, "home")

    # ----------------------------------------------------------------- description
    @property
    def locked(self) -> dict[str, float]:
        """The locked joints (their URDF names) and the values they are held at [rad or m]."""
        m, q = self._full_model, self._q_locked
        out = {}
        for j in self._locked_joint_ids:
            i = m.idx_qs[j]
            out[m.names[j]] = (float(np.arctan2(q[i + 1], q[i])) if m.nqs[j] == 2
                               else float(q[i]))
        return out

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def joint_names(self) -> list[str]:
        return list(self.model.names)[1:]

    @property
    def frame_names(self) -> list[str]:
        return [f.name for f in self.model.frames]

    @property
    def q_lower(self) -> np.ndarray:
        """Lower joint position limits [rad or m]."""
        return self.model.lowerPositionLimit.copy()

    @property
    def q_upper(self) -> np.ndarray:
        return self.model.upperPositionLimit.copy()

    @property
    def effort_limit(self) -> np.ndarray:
        """Joint effort limits [N·m or N]; 0 where the URDF gives none."""
        return self.model.effortLimit.copy()

    @property
    def torque_limit(self) -> np.ndarray:
        """The torques a plant saturates at [N·m or N]: the effort limits, inf where absent."""
        limit = self.model.effortLimit
        return np.where(limit > 0, limit, np.inf)

    @property
    def velocity_limit(self) -> np.ndarray:
        """Joint velocity limits [rad/s or m/s]."""
        return self.model.velocityLimit.copy()

    @property
    def gravity_enabled(self) -> bool:
        return bool(np.any(self.model.gravity.linear != 0))

    def frame_id(self, name: str) -> int:
        """Index of frame ``name``; raises FrameNotFound listing the valid frames."""
        if not self.model.existFrame(name):
            raise FrameNotFound(name, self.frame_names)
        try:
            return self.model.getFrameId(name)
        except ValueError:  # both a joint frame and a body frame share the name (Pinocchio ≥ 4)
            return self.model.getFrameId(name, pin.FrameType.BODY)

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, ee={self.ee_frame!r}, "
            f"task={self.task_kind!r}, gravity={'on' if self.gravity_enabled else 'off'})"
        )

    # ----------------------------------------------------------------- checks
    def check_q(self, q, name: str = "q") -> np.ndarray:
        return as_vector(name, q, self.nq)

    def check_v(self, v, name: str = "v") -> np.ndarray:
        return as_vector(name, v, self.nv)

    # ----------------------------------------------------------------- kinematics
    def frame_placement(self, q, frame: str | None = None) -> pin.SE3:
        """World placement of ``frame`` (default: the end effector) at ``q``."""
        frame_id = self.ee_frame_id if frame is None else self.frame_id(frame)
        q = self.check_q(q)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, frame_id).copy()

    def frame_position(self, q, frame: str | None = None) -> np.ndarray:
        """World position of ``frame`` at ``q`` [m]."""
        return self.frame_placement(q, frame).translation.copy()

    # ----------------------------------------------------------------- dynamics
    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia M(q) (CRBA), full and symmetric [kg·m²]."""
        return mass_matrix(self.model, self.data, self.check_q(q))

    def nonlinear_effects(self, q, v) -> np.ndarray:
        """n(q, v) = C(q, v)·v + g(q) [N·m]."""
        return pin.nonLinearEffects(self.model, self.data, self.check_q(q), self.check_v(v)).copy()

    def gravity(self, q) -> np.ndarray:
        """Generalised gravity g(q) [N·m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, self.check_q(q)).copy()

    def inverse_dynamics(self, q, v, a) -> np.ndarray:
        """τ = M(q)·a + n(q, v) by RNEA [N·m]."""
        a = as_vector("a", a, self.nv)
        return pin.rnea(self.model, self.data, self.check_q(q), self.check_v(v), a).copy()

    def forward_dynamics(self, q, v, tau) -> np.ndarray:
        """a = M(q)⁻¹(τ − n(q, v)) by ABA [rad/s²]."""
        tau = as_vector("tau", tau, self.nv)
        return pin.aba(self.model, self.data, self.check_q(q), self.check_v(v), tau).copy()

    # ----------------------------------------------------------------- copies
    def copy(self) -> Robot:
        """An independent copy (own model and data): what a perturbed plant is built from."""
        other = copy.copy(self)
        other.model = self.model.copy()
        other.data = other.model.createData()
        other._visual_model = None
        return other

    def with_gravity(self, enabled: bool) -> Robot:
        """A copy with gravity on (9.81 m/s² along −z) or off."""
        other = self.copy()
        other.model.gravity = pin.Motion(GRAVITY if enabled else np.zeros(3), np.zeros(3))
        return other

    # ----------------------------------------------------------------- geometry
    @property
    def mesh_roots(self) -> dict[str, Path]:
        """Each mesh file (resolved) → its root, the folder its textures may be read from:
        its package's folder, or the URDF's (see :mod:`stack.model.urdf_meshes`)."""
        return mesh_roots(self.urdf_xml, self.urdf_path.parent, self.package_dirs)

    @property
    def visual_model(self) -> pin.GeometryModel:
        """The visual geometry (meshes or URDF primitives), built on first use from the mesh
        files inside their roots only; a file that is not a mesh is RobotLoadError."""
        if self._visual_model is None:
            xml = confined_xml(self.urdf_xml, self.urdf_path.parent, self.package_dirs)
            try:
                with _captured_stderr():
                    geom = pin.buildGeomFromUrdfString(
                        self._full_model, xml, pin.GeometryType.VISUAL, package_dirs=[]
                    )
            except (RuntimeError, ValueError) as exc:
                raise RobotLoadError(
                    f"the visual geometry of {str(self.urdf_path)!r} cannot be built: "
                    f"{_mesh_loader_message(str(exc))}"
                ) from None
            if self._locked_joint_ids:
                _, geom = pin.buildReducedModel(
                    self._full_model, geom, self._locked_joint_ids, self._q_locked
                )
            self._visual_model = geom
        return self._visual_model


def _mesh_loader_message(text: str) -> str:
    """The lines of Pinocchio's or the mesh loader's error that say what failed (not where in
    its source), joined into one."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    said = [ln.removeprefix("message: ") for ln in lines
            if not ln.startswith(("From file:", "in function:", "at line:", "Hint:"))]
    return "; ".join(said[:2]) or "the mesh loader failed"


def _read_urdf(path: Path) -> tuple[str, ET.Element]:
    """The URDF's text and its parsed XML root."""
    if path.is_dir():
        raise RobotLoadError(f"{str(path)!r} is a folder; give the path of a .urdf file")
    if not path.is_file():
        raise RobotLoadError(f"URDF file {str(path)!r} does not exist")
    text = path.read_text(encoding="utf-8", errors="replace")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotLoadError(f"URDF file {str(path)!r} is not well-formed XML: {exc}") from None
    if root.tag != "robot":
        raise RobotLoadError(f"URDF file {str(path)!r} has root <{root.tag}>, expected <robot>")
    return text, root


class _Captured:
    text = ""


@contextlib.contextmanager
def _captured_stderr():
    """What C code writes to standard error (file descriptor 2) meanwhile, kept in ``.text``
    instead of printed: urdfdom's complaints, which the caller shows in its own words."""
    captured = _Captured()
    try:
        saved = os.dup(2)
    except OSError:  # no usable stderr: nothing to capture
        yield captured
        return
    with tempfile.TemporaryFile() as sink:
        try:
            os.dup2(sink.fileno(), 2)
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            captured.text = sink.read().decode("utf-8", errors="replace")


def _urdfdom_lines(text: str) -> list[str]:
    """urdfdom's messages, one line each (its 'Error:' / 'at line N in ...' pairs joined)."""
    lines = [" ".join(line.split()) for line in text.splitlines() if line.strip()]
    out: list[str] = []
    for line in lines:
        if line.startswith("at line") and out:
            continue  # the source location of urdfdom's own code: not the user's
        out.append(line)
    return out


def _default_ee_frame(model: pin.Model) -> str:
    """The last frame of the kinematic chain: the deepest body or fixed frame."""
    depth = [0] * model.njoints  # joints are numbered after their parents
    for j in range(1, model.njoints):
        depth[j] = depth[model.parents[j]] + 1
    best, best_depth = model.frames[-1].name, -1
    for frame in model.frames:
        d = depth[frame.parentJoint]
        if frame.type in (pin.FrameType.BODY, pin.FrameType.FIXED_JOINT) and d >= best_depth:
            best, best_depth = frame.name, d
    return best


def _task_kind(model: pin.Model) -> str:
    """``"planar"`` when all joints are revolute (two or more) with parallel axes, else
    ``"position"``."""
    if planar_axis(model, min_revolute=2, revolute_only=True) is not None:
        return "planar"
    return "position"


def load_robot(
    spec: str | Path = "two_link",
    *,
    package_dirs: list[str | Path] | tuple = (),
    ee_frame: str | None = None,
    gravity: bool = True,
    locked_joints: list[str] | tuple = (),
    require_meshes: bool = True,
    home=None,
) -> Robot:
    """Build a :class:`Robot` from a catalogue name or a URDF path.

    Parameters
    ----------
    spec : a catalogued arm's name (``"two_link"``, the default, ``"two_link_unit"``, …) or the
        path of a ``.urdf`` file.
    package_dirs : directories that hold the packages of ``package://`` mesh URIs.
    ee_frame : the end-effector frame; default: the catalogue's, or the chain's last frame.
    gravity : gravity 9.81 m/s² along −z when True, none when False.
    locked_joints : joint names removed from the model (in addition to the catalogue's), each
        held at its catalogued home value, or at zero.
    require_meshes : raise MeshNotFound when a mesh URI resolves to no file (else a finding).
    home : a default configuration [rad]; default: the catalogue's, or the middle of the limits
        clipped to ±0 where the limits are infinite.

    Raises
    ------
    UnknownRobot, RobotLoadError, MeshNotFound, FrameNotFound, InvalidArgument
    """
    spec_str = str(spec)
    arm = None
    if spec_str.endswith(".urdf") or "/" in spec_str or Path(spec_str).suffix:
        path = Path(spec_str).expanduser()
        name = path.stem
    else:
        arm = catalogue.arm_spec(spec_str)
        path = catalogue.urdf_path(arm)
        name = arm.name
    dirs = [Path(d).expanduser() for d in package_dirs]
    if arm is not None:
        dirs += catalogue.package_dirs(arm)
    for d in dirs:
        if not d.is_dir():
            raise RobotLoadError(f"package directory {str(d)!r} does not exist")
    xml, root = _read_urdf(path)
    validate_urdf(root, str(path))
    missing = unresolved_meshes(xml, path.parent, dirs)
    if missing and require_meshes:
        raise MeshNotFound(missing, [str(d) for d in dirs])
    outside = outside_meshes(xml, path.parent, dirs)
    if outside:
        raise MeshOutsideRoots(outside)
    try:
        with _captured_stderr() as urdfdom:  # its own "Error:" lines, said here in ours
            full_model = pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as exc:
        said = "; ".join(_urdfdom_lines(urdfdom.text)[:3])
        raise RobotLoadError(
            f"Pinocchio cannot build a model from {str(path)!r}: {' '.join(str(exc).split())}"
            + (f" (urdfdom: {said})" if said else "")
        ) from None
    require_finite(full_model, str(path))
    full_model.gravity = pin.Motion(GRAVITY if gravity else np.zeros(3), np.zeros(3))

    # the catalogue's locks first, then the user's (which add to them)
    arm_locks = list(arm.locked_joints) if arm else []
    arm_values = dict(zip(arm.locked_joints, arm.locked_values)) if arm else {}
    user_locks = [j for j in locked_joints if j not in arm_locks]
    # a catalogued home is given for the joints left after the catalogue's locks
    kept = [n for n in list(full_model.names)[1:] if n not in arm_locks]
    home_of = dict(zip(kept, arm.home)) if arm and arm.home is not None else {}
    lock_ids, q_full = [], pin.neutral(full_model)
    for joint in arm_locks + user_locks:
        if not full_model.existJointName(joint):
            raise UnknownName("joint", joint, list(full_model.names)[1:])
        jid = full_model.getJointId(joint)
        lock_ids.append(jid)
        value = arm_values.get(joint, home_of.get(joint))  # held there, or at neutral
        if value is not None:
            q_full[full_model.joints[jid].idx_q] = value
    model = pin.buildReducedModel(full_model, lock_ids, q_full) if lock_ids else full_model
    need = DATAS_PER_RUN * DATA_BYTES_PER_NV3 * float(model.nv) ** 3
    free = too_big(need)
    if free is not None:
        raise RobotLoadError(
            f"{str(path)!r} has {model.nv} degrees of freedom: Pinocchio's work data for it "
            f"grows as nv³, about {size(need / DATAS_PER_RUN)} each, and a run needs several "
            f"({size(need)}), more than half of the {free} available: lock joints out "
            "(--lock JOINT) or use a smaller model"
        )

    frame = ee_frame or (arm.ee_frame if arm else _default_ee_frame(model))
    if home is None and home_of:
        home = np.array([home_of[n] for n in list(model.names)[1:]])
    if home is None:
        lo, hi = model.lowerPositionLimit, model.upperPositionLimit
        finite = np.isfinite(lo) & np.isfinite(hi) & (hi - lo < 1e3)
        home = np.where(finite, 0.5 * (lo + hi), 0.0)
        home = pin.neutral(model) if model.nq != model.nv else home
    findings = check_model(model, xml, path.parent, dirs)
    findings += [Finding("warning", f"urdfdom: {line}") for line in _urdfdom_lines(urdfdom.text)]
    return Robot(
        model,
        name=name,
        urdf_path=path,
        urdf_xml=xml,
        ee_frame=frame,
        task_kind=arm.task if arm else _task_kind(model),
        home=home,
        package_dirs=dirs,
        findings=findings,
        full_model=full_model,
        locked_joint_ids=lock_ids,
        q_locked=q_full,
    )
