"""Laws a user brings: ``path/to/my_law.py:MyLaw`` or ``package.module:MyLaw``.

The class must be a subclass of :class:`stack.controllers.Controller` that implements
``compute``; it is then built and run like a registered law (logs, plots, views, sweeps). A
file is loaded by its path (once per process while it is unchanged), a module by import. Every
mistake — a missing file or module, code that fails to import, a missing class, a class that is
not a controller — raises InvalidArgument with one line naming it.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
import traceback
from pathlib import Path

from stack.controllers.base import COMMANDS, Controller
from stack.errors import InvalidArgument, StackError
from stack.reference import SPACES

_FORM = "give FILE.py:Class or package.module:Class"
_loaded: dict[tuple, object] = {}  # (path, mtime, size) → module


def is_plugin(name: str) -> bool:
    """Whether a controller name is a user's ``target:Class`` (registered names have no colon)."""
    return ":" in name


def _is_path(target: str) -> bool:
    return target.endswith(".py") or "/" in target or "\\" in target


def resolve_path(name: str) -> str:
    """``name`` with a user's law file made absolute (a sweep's workers and a resumed sweep
    then find the same file wherever they run); any other name as it is."""
    if not is_plugin(name):
        return name
    target, _, class_name = name.rpartition(":")
    if not _is_path(target.strip()):
        return name
    return f"{Path(target.strip()).expanduser().resolve()}:{class_name}"


def _where(exc: BaseException, path: Path | None) -> str:
    """' (line N)' of the innermost frame in the user's file, if any."""
    if isinstance(exc, SyntaxError) and exc.lineno:
        return f" (line {exc.lineno})"
    if path is not None:
        for frame in reversed(traceback.extract_tb(exc.__traceback__)):
            if Path(frame.filename).resolve() == path:
                return f" (line {frame.lineno})"
    return ""


def failure(spec: str, what: str, exc: BaseException, path: Path | None = None) -> InvalidArgument:
    """One line for an exception raised by a user's code: its type, message and the line of
    ``path`` (the user's file) it came from."""
    if isinstance(exc, SystemExit):
        return InvalidArgument(f"controller {spec!r}: {what} called exit({exc.code})")
    text = exc.msg if isinstance(exc, SyntaxError) else str(exc)
    text = " ".join(str(text).split())
    detail = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return InvalidArgument(f"controller {spec!r}: {what} failed: {detail}{_where(exc, path)}")


def source_file(cls: type) -> Path | None:
    """The file a class was defined in, if it has one."""
    try:
        return Path(inspect.getsourcefile(cls)).resolve()
    except (TypeError, OSError):
        return None


def _load_file(spec: str, target: str):
    path = Path(target).expanduser().resolve()
    if not path.is_file():
        kind = "is a folder" if path.is_dir() else "does not exist"
        raise InvalidArgument(f"controller {spec!r}: file {target!r} {kind}; {_FORM}")
    stat = path.stat()
    key = (str(path), stat.st_mtime_ns, stat.st_size)
    if key in _loaded:
        return _loaded[key]
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    module_name = f"stack_user_law_{path.stem}_{digest}"  # unique: never shadows a real module
    module_spec = importlib.util.spec_from_file_location(module_name, path)
    if module_spec is None or module_spec.loader is None:
        raise InvalidArgument(f"controller {spec!r}: {target!r} is not a Python file; {_FORM}")
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[module_name] = module  # dataclasses and pickling look the module up by name
    try:
        module_spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:
        del sys.modules[module_name]
        raise failure(spec, f"loading {target!r}", exc, path) from None
    _loaded[key] = module
    return module


def _load_module(spec: str, target: str):
    try:
        return importlib.import_module(target)
    except ModuleNotFoundError as exc:
        if exc.name and (target == exc.name or target.startswith(exc.name + ".")):
            raise InvalidArgument(
                f"controller {spec!r}: no module named {target!r} (nor a file: a path ends in "
                f".py); {_FORM}"
            ) from None
        raise failure(spec, f"importing {target!r}", exc) from None
    except (Exception, SystemExit) as exc:
        raise failure(spec, f"importing {target!r}", exc) from None


def load_law_class(spec: str) -> type[Controller]:
    """The Controller subclass that ``spec`` (``FILE.py:Class`` or ``module:Class``) names."""
    target, _, class_name = spec.rpartition(":")
    target, class_name = target.strip(), class_name.strip()
    if not target or not class_name:
        raise InvalidArgument(f"controller {spec!r} names no {'class' if target else 'file'}; "
                              f"{_FORM}")
    module = _load_file(spec, target) if _is_path(target) else _load_module(spec, target)
    cls = getattr(module, class_name, None)
    if cls is None:
        found = sorted(
            n for n, obj in vars(module).items()
            if inspect.isclass(obj) and issubclass(obj, Controller) and obj.__module__ ==
            module.__name__
        )
        listed = ", ".join(found) if found else "none"
        raise InvalidArgument(
            f"controller {spec!r}: {target!r} has no {class_name!r}; the controllers it "
            f"defines: {listed}"
        )
    if not (inspect.isclass(cls) and issubclass(cls, Controller)):
        kind = "a class" if inspect.isclass(cls) else f"a {type(cls).__name__}"
        raise InvalidArgument(
            f"controller {spec!r}: {class_name!r} is {kind}, not a subclass of "
            "stack.controllers.Controller"
        )
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        raise InvalidArgument(f"controller {spec!r}: {class_name} does not implement {missing}")
    for attr, valid in (("command", COMMANDS), ("space", SPACES)):
        if getattr(cls, attr) not in valid:
            raise InvalidArgument(
                f"controller {spec!r}: {class_name}.{attr} is {getattr(cls, attr)!r}; valid: "
                f"{', '.join(valid)}"
            )
    _check_signature(spec, cls)
    return cls


def _check_signature(spec: str, cls: type) -> None:
    """A law is built as Class(robot, **gains), a task law as Class(robot, task, **gains)."""
    expected = ("robot", "task") if cls.space == "task" else ("robot",)
    try:
        params = list(inspect.signature(cls).parameters.values())
    except (TypeError, ValueError):
        return  # no signature to read: its construction speaks for itself
    positional = [p.name for p in params if p.kind in (p.POSITIONAL_ONLY,
                                                         p.POSITIONAL_OR_KEYWORD)]
    taken = positional[: len(expected)]
    if len(taken) < len(expected) or set(taken) & set(cls.gain_names):
        raise InvalidArgument(
            f"controller {spec!r}: a {cls.space}-space law is built as {cls.__name__}"
            f"({', '.join(expected)}, gains...), but its __init__ takes "
            f"({', '.join(positional) or 'no positional arguments'})"
        )


def build_users_law(spec: str, cls: type, args: tuple, kwargs: dict) -> Controller:
    """``cls(*args, **kwargs)``, a user's law; what goes wrong in its __init__, or what it
    leaves undone (the base's __init__, its gains), is one line naming it."""
    try:
        controller = cls(*args, **kwargs)
    except (StackError, KeyboardInterrupt):
        raise
    except (Exception, SystemExit) as exc:
        raise failure(spec, f"building {cls.__name__}", exc, source_file(cls)) from None
    missing = [a for a in ("robot", "model", "data", "kernel") if not hasattr(controller, a)]
    if missing:
        raise InvalidArgument(
            f"controller {spec!r}: {cls.__name__}.__init__ must call super().__init__(robot) "
            f"(no {', '.join(missing)})"
        )
    unset = [g for g in cls.gain_names if g not in controller._gain_matrices]
    if unset:
        raise InvalidArgument(
            f"controller {spec!r}: {cls.__name__}.__init__ must set its gains with "
            f"set_gains({', '.join(f'{g}=...' for g in unset)})"
        )
    return controller


def run_users_law(spec: str | None, cls: type, run):
    """``run()``, a simulation with a user's law (``spec``; None: a registered law, run as
    it is); what goes wrong in the law's code while it runs is one line naming it (a
    registered law's bug keeps its traceback)."""
    if spec is None:
        return run()
    try:
        return run()
    except (StackError, KeyboardInterrupt):
        raise
    except (Exception, SystemExit) as exc:
        raise failure(spec, f"running {cls.__name__}", exc, source_file(cls)) from None
