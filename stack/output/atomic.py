"""Files written whole or not at all: into a temporary name beside the target, then renamed.

A process killed while writing leaves at most a ``.part`` file, never a truncated file under
the real name that looks complete; a failed write (a full disk, a read-only folder) removes
its temporary file and raises the OSError.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

_UMASK = os.umask(0o022)
os.umask(_UMASK)  # (read by setting it: the mode a plain open() would give, for mkstemp's file)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write; renamed onto ``path`` when the block ends
    without an exception, removed otherwise."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp's 0600 would make the result private
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` whole or not at all."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    return Path(path)


def probe_writable(path: str | Path) -> None:
    """Raise the OSError that writing a file at ``path`` would meet (a read-only or missing
    folder, no permission), by creating and removing a temporary file in its nearest existing
    folder; nothing is left behind."""
    folder = Path(path).expanduser().absolute().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        fd, tmp = tempfile.mkstemp(prefix=".probe.", suffix=".part", dir=folder)
    except OSError as exc:
        exc.filename = str(folder)  # the folder that refused, not the temporary name
        raise
    os.close(fd)
    os.unlink(tmp)
