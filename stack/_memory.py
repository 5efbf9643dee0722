"""How much memory this machine has free, for the guards that refuse what would not fit."""

from __future__ import annotations

import os

SHARE = 0.5  # a run may plan to use at most this share of the memory available [-]


def available_bytes() -> int | None:
    """Memory available to a new allocation [B] (Linux's MemAvailable), or None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def size(n_bytes: float) -> str:
    """``n_bytes`` in words: 512 MB, 4.3 GB."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes:.0f} B"


def too_big(n_bytes: float) -> str | None:
    """None when ``n_bytes`` fits in :data:`SHARE` of the available memory, else how much is
    available, in words (for the refusal's message)."""
    free = available_bytes()
    if free is None or n_bytes <= SHARE * free:
        return None
    return size(free)
