"""The :class:`Finding` type: one plain-words result of a model or URDF check.

Produced by :mod:`stack.model.urdf_inspect` and :mod:`stack.model.check`; kept here, below both, so
neither imports the other for it.
"""

from __future__ import annotations

from typing import NamedTuple


class Finding(NamedTuple):
    """One check's result, with a message a user can act on."""

    level: str  # "info", "warning" or "error"
    message: str

    def __str__(self) -> str:
        return f"{self.level}: {self.message}"
