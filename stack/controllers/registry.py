"""The registry of control laws: one row per law, and the one way to build a law by name.

A row (:class:`LawSpec`) declares a law once: its class (which carries its name, command,
space and gains), a one-line description, the command-line gain flags where they differ from
the constructor's names, whether it has a compiled kernel (:mod:`stack.controllers.kernels`),
whether it takes an arm's tuned gains by default, and a batched form where its class defines
a ``compute_batch`` beside its Python body (:mod:`stack.batch`). Every list reads it:
``--controller`` and ``--list-controllers``, the sweep's gain names, the bench rows, the
batched laws; a test holds the compiled kernels' names to it.

A law a user brings (``path/to/my_law.py:MyLaw`` or ``package.module:MyLaw``) gets a row of its
own when it is named (:func:`law`), so it is built and run like a registered one.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

from stack.controllers import kernels
from stack.controllers.adaptive import AdaptiveComputedTorque
from stack.controllers.base import BACKENDS, Controller
from stack.controllers.cascade import Backstepping
from stack.controllers.joint import ComputedTorque, FeedForward, PDGravity, PIDGravity
from stack.controllers.kinematic import KinematicOpenLoop, KinematicP, KinematicPI, ResolvedRate
from stack.controllers.learned import LearnedComputedTorque
from stack.controllers.mpc import MPC
from stack.controllers.plugin import build_users_law, is_plugin, load_law_class, source_file
from stack.controllers.qp import QPComputedTorque, QPInverseDynamics, QPResolvedRate
from stack.controllers.task import (
    OperationalSpace,
    TaskFeedForward,
    TaskPDGravity,
    TaskPIDGravity,
)
from stack.errors import InvalidArgument, UnknownName

GAIN_FLAGS = ("kp", "kd", "ki")  # the generic gain flags of the command line and the sweeps


@dataclass(frozen=True)
class LawSpec:
    """One law of the registry (or a law a user brings: ``plugin`` is then its spec).

    cls : the Controller subclass; its ``name`` is the registry name.
    description : one line for ``--list-controllers``.
    kernel : it has a compiled kernel in ``kernels/`` (tested against the extension).
    flags : (command-line gain flag, constructor gain) pairs where they differ (backstepping:
        kp → k1, kd → k2).
    tuned : ``"joint"`` or ``"task"``: where the user gives no kp or kd, it takes the arm's
        tuned ``joint_gains`` or ``task_gains`` (:class:`~stack.model.catalogue.ArmDefaults`).
    plugin : ``"path.py:Class"`` or ``"module:Class"`` for a law a user brought, else None.
    """

    cls: type[Controller]
    description: str
    kernel: bool = False
    flags: tuple[tuple[str, str], ...] = ()
    tuned: str | None = None
    plugin: str | None = None

    @property
    def name(self) -> str:
        return self.plugin or self.cls.name

    @property
    def gains(self) -> tuple[str, ...]:
        """The constructor's gain names, as :meth:`Controller.set_gains` takes them."""
        return self.cls.gain_names

    @property
    def gain_flags(self) -> tuple[str, ...]:
        """The command-line flags that set its gains (``kp``, ``kd``, ``ki``), in its order."""
        inverse = {gain: flag for flag, gain in self.flags}
        return tuple(inverse.get(g, g) for g in self.gains)

    @property
    def flag_units(self) -> dict[str, str]:
        """The unit of each gain flag it takes (``{"kp": "1/s²", …}``), where its class says."""
        return {flag: self.cls.gain_units[gain] for flag, gain in zip(self.gain_flags, self.gains)
                if gain in self.cls.gain_units}

    @property
    def batched(self) -> bool:
        """Whether it has a batched form for :mod:`stack.batch`: a ``compute_batch`` defined
        by its class itself (a subclass that changes ``compute`` does not inherit one)."""
        return callable(vars(self.cls).get("compute_batch"))

    def source(self) -> dict | None:
        """Where a user's law came from, for the run's record: its spec, class, file and the
        file's SHA-256 (None for a registered law)."""
        if self.plugin is None:
            return None
        path = source_file(self.cls)
        out = {"spec": self.plugin, "class": self.cls.__qualname__,
               "file": None if path is None else str(path)}
        if path is not None:
            out["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
        return out

    def constructor_gains(self, **flags) -> dict:
        """Gain flags (kp, kd, ki; None: the law's default) as constructor arguments.

        A gain the law does not take is an error: nothing the user asked for is dropped.
        """
        given = {k: v for k, v in flags.items() if v is not None}
        unused = [k for k in given if k not in self.gain_flags]
        if unused:
            takes = ", ".join(self.gain_flags) or "no gains"
            raise InvalidArgument(
                f"controller {self.name!r} takes {takes}; {', '.join(unused)} given"
            )
        mapping = dict(self.flags)
        return {mapping.get(k, k): v for k, v in given.items()}


def _rows(*specs: LawSpec) -> dict[str, LawSpec]:
    return {spec.name: spec for spec in specs}


LAWS: dict[str, LawSpec] = _rows(
    LawSpec(KinematicOpenLoop, "joint velocity = reference velocity (E1)"),
    LawSpec(KinematicP, "joint velocity with P feedback (E2)", kernel=True),
    LawSpec(KinematicPI, "joint velocity with PI feedback (E3)", kernel=True),
    LawSpec(FeedForward, "inverse dynamics of the joint reference, open loop (E5)"),
    LawSpec(ComputedTorque, "joint-space computed torque (E6)", kernel=True, tuned="joint"),
    LawSpec(PDGravity, "joint PD + gravity compensation", kernel=True),
    LawSpec(PIDGravity, "joint PID + gravity compensation (E7)", kernel=True),
    LawSpec(ResolvedRate, "task-space resolved-rate kinematic control (E4)", kernel=True),
    LawSpec(
        TaskFeedForward,
        "task-space inverse dynamics of the reference, open loop (E9)",
        kernel=True,
    ),
    LawSpec(
        OperationalSpace,
        "task-space computed torque / operational-space control (E10)",
        kernel=True,
        tuned="task",
    ),
    LawSpec(TaskPDGravity, "task-space PD + gravity compensation (E11)", kernel=True),
    LawSpec(TaskPIDGravity, "task-space PID + gravity compensation (E12)", kernel=True),
    LawSpec(
        Backstepping,
        "cascade / backstepping on task position and joint velocity (E8)",
        kernel=True,
        flags=(("kp", "k1"), ("kd", "k2")),
    ),
    LawSpec(AdaptiveComputedTorque, "adaptive computed torque (Slotine–Li): the inertial "
            "parameters estimated online", kernel=True, flags=(("kp", "lam"),)),
    LawSpec(LearnedComputedTorque, "computed torque plus a residual torque learned from earlier "
            "runs by Gaussian-process regression (--residual DIR of learn.py)", tuned="joint"),
    LawSpec(QPComputedTorque, "joint-space computed torque as a QP under the joint limits (ProxQP)",
            kernel=True, tuned="joint"),
    LawSpec(QPInverseDynamics,
            "task-space inverse dynamics as a QP under the joint limits (ProxQP)", kernel=True,
            tuned="task"),
    LawSpec(QPResolvedRate, "resolved-rate (differential IK) as a QP under the joint position "
            "and velocity limits (ProxQP)"),
    LawSpec(MPC, "model predictive control on crocoddyl: Box-FDDP under the torque limits, "
            "or CSQP under the torque, velocity and position limits (joint or task space)"),
)


def law(name: str) -> LawSpec:
    """The row of law ``name``: a registered name, or a user's ``file.py:Class`` /
    ``module:Class`` (loaded now). Raises UnknownName listing the registered laws."""
    if name in LAWS:
        return LAWS[name]
    if is_plugin(name):
        cls = load_law_class(name)
        doc = (cls.__doc__ or "").strip().splitlines()
        return LawSpec(cls, doc[0] if doc else f"{cls.__name__} (a user's law)", plugin=name)
    if name.endswith(".py") or "/" in name:
        raise InvalidArgument(
            f"controller {name!r} names a file but no class: give {name}:ClassName"
        )
    error = UnknownName("controller", name, LAWS)
    error.args = (f"{error.args[0]}; or a law of your own: FILE.py:Class",)
    raise error


def make_controller(
    name: str | LawSpec,
    robot,
    task=None,
    *,
    kp=None,
    kd=None,
    ki=None,
    backend: str = "auto",
    **options,
) -> Controller:
    """Build law ``name`` for ``robot`` (and ``task`` for a task-space law) on ``backend``.

    Gains are the generic flags (kp, kd, ki; None: the law's default), mapped to the law's
    own names; ``options`` go to its constructor (None values left out). ``backend`` is
    ``"auto"`` (the compiled kernel where one applies, else Python), ``"compiled"`` (the
    kernel, or InvalidArgument saying why there is none) or ``"python"``.
    """
    spec = name if isinstance(name, LawSpec) else law(name)
    if backend not in BACKENDS:
        raise InvalidArgument(f"unknown backend {backend!r}; valid backends: {', '.join(BACKENDS)}")
    kwargs = spec.constructor_gains(kp=kp, kd=kd, ki=ki)
    options = {k: v for k, v in options.items() if v is not None}
    twice = sorted(set(options) & set(kwargs))
    if twice:
        raise InvalidArgument(f"gain {', '.join(twice)} of {spec.name!r} given twice")
    kwargs.update(options)
    cls = spec.cls
    if cls.space == "task" and task is None:
        from stack.task_space import TaskSpace

        task = TaskSpace(robot)
    args = (robot, task) if cls.space == "task" else (robot,)
    if spec.plugin is None:
        controller = cls(*args, **kwargs)
    else:  # a user's law: what goes wrong in its __init__ is one line naming it
        controller = build_users_law(spec.plugin, cls, args, kwargs)
    if backend == "python":  # the Python bodies of its parts too (the mpc law's)
        in_python = getattr(controller, "run_parts_in_python", None)
        if in_python is not None:
            in_python()
    else:
        reason = why_no_kernel(spec, controller)
        if reason is None:
            controller.kernel = kernels.build(controller, cls)
        elif backend == "compiled":
            raise InvalidArgument(f"no compiled kernel for {spec.name!r}: {reason}")
    return controller


def why_no_kernel(spec: LawSpec, controller: Controller) -> str | None:
    """Why ``controller``, built from row ``spec``, cannot run a compiled kernel (None: it can)."""
    if not spec.kernel:
        kind = "a user's law" if spec.plugin else "a law"
        return f"{spec.name!r} is {kind} without a compiled kernel (its Python body runs)"
    return kernels.why_not(controller, spec.cls)


__all__ = ["GAIN_FLAGS", "LAWS", "LawSpec", "law", "make_controller", "why_no_kernel"]
