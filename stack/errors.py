"""The package's exceptions: one root, :class:`StackError`, and a child per kind of mistake.

Every message names what was wrong and, where there is a finite set, the valid choices, so
the command line can print it as one line and exit with status 2.
"""

from __future__ import annotations

from collections.abc import Iterable


def _choices(valid: Iterable[str], limit: int = 40) -> str:
    names = sorted(valid)
    shown = ", ".join(names[:limit])
    return shown + (f", … ({len(names)} in all)" if len(names) > limit else "")


class StackError(Exception):
    """Root of every error this package raises on purpose."""


class InvalidArgument(StackError, ValueError):
    """A value of the wrong shape, sign or kind was given."""


class UnknownName(InvalidArgument):
    """A name (robot, frame, controller, preset, …) that is not among the valid ones."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]):
        self.kind, self.name, self.valid = kind, name, sorted(valid)
        plural = kind[:-1] + "ies" if kind.endswith("y") and kind[-2:-1] not in "aeiou" else (
            kind + "s")
        super().__init__(f"unknown {kind} {name!r}; valid {plural}: {_choices(self.valid)}")


class UnknownRobot(UnknownName):
    def __init__(self, name: str, valid: Iterable[str]):
        super().__init__("robot", name, valid)
        self.args = (str(self.args[0]) + " (or give the path of a .urdf file)",)


class FrameNotFound(UnknownName):
    def __init__(self, name: str, valid: Iterable[str]):
        super().__init__("frame", name, valid)


class RobotLoadError(StackError):
    """A URDF that is missing, malformed or that Pinocchio cannot build a model from."""


class MeshNotFound(RobotLoadError):
    """``package://`` or relative mesh URIs that resolve to no file."""

    def __init__(self, uris: list[str], package_dirs: list[str]):
        self.uris = uris
        searched = ", ".join(package_dirs) if package_dirs else "none given"
        more = f" and {len(uris) - 3} more" if len(uris) > 3 else ""
        super().__init__(
            f"{len(uris)} mesh URI(s) do not resolve, e.g. {', '.join(uris[:3])}{more}; "
            f"package directories searched: {searched}; pass --package-dir DIR (the folder "
            "that holds the package folder) or load without meshes"
        )


class MeshOutsideRoots(RobotLoadError):
    """Mesh URIs whose files lie outside their roots (a ``package://`` URI: the folder of the
    package it names; a path: the URDF's folder; see :mod:`stack.model.urdf_meshes`): refused,
    never read. ``outside``: the :class:`stack.model.urdf_meshes.MeshFile` of each."""

    def __init__(self, outside: list):
        self.outside = outside
        first = outside[0]
        more = f" (and {len(outside) - 1} more)" if len(outside) > 1 else ""
        super().__init__(
            f"mesh URI {first.uri!r} names {str(first.path.resolve())!r}{more}, outside its "
            f"root {str(first.root)!r} ({first.where}): a package:// URI is read only inside "
            "the package it names, a relative, absolute or file:// path only inside the URDF's "
            "folder; to use a file elsewhere, name it package://NAME/... and pass --package-dir "
            "with the folder that holds NAME"
        )


class Unreachable(StackError):
    """A task-space target outside the arm's workspace."""


class NotConverged(StackError):
    """An iterative solver (numerical IK) stopped before reaching its tolerance."""


class ViewerError(StackError):
    """The Meshcat server could not start, or did not answer in time."""


class SimulationDiverged(StackError):
    """A run produced NaN/inf or left its state bound; ``time`` and ``cause`` say where and why."""

    def __init__(self, time: float, cause: str):
        self.time, self.cause = time, cause
        super().__init__(f"simulation diverged at t = {time:.6g} s: {cause}")


class ControlFailed(StackError):
    """A control law could not compute a command (a QP without a solution): ``time`` [s] and
    ``cause``. The runner stops the run there, as at a divergence, and keeps the log."""

    def __init__(self, time: float, cause: str):
        self.time, self.cause = time, cause
        super().__init__(f"the controller failed at t = {time:.6g} s: {cause}")


class DependencyError(StackError):
    """An installed library that cannot run here (crocoddyl built on another Pinocchio): the
    message names the versions found and what to install."""


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C (or SIGTERM, which the command line turns into this): ``log``
    holds every step done, marked ``interrupted``. A KeyboardInterrupt, so that code which does
    not look for it stops as it would."""

    def __init__(self, log):
        super().__init__("run interrupted")
        self.log = log
