"""Giving freed heap memory back to the operating system between the stages of a detection.

glibc keeps the memory a process frees in its arenas (one per thread that allocated) for reuse, so
the resident set after a stage that ran on threads stays at that stage's peak, and the next stage's
own peak comes on top of it. :func:`give_back` hands the free pages back: the proposals of a medium
plant on two threads left 0.9x the xyz array resident that the tracking and the recovery never used.
"""

from __future__ import annotations

import ctypes
import gc

__all__ = ["give_back", "trim_heap"]

_libc: ctypes.CDLL | None | bool = None


def give_back() -> bool:
    """Collect garbage and return the free heap pages of every arena to the system.

    Returns
    -------
    bool
        True when the C library trimmed its heap (glibc), False where it cannot (another libc).
    """
    gc.collect()
    return trim_heap()


def trim_heap() -> bool:
    """Return the free heap pages of every arena to the system, without collecting garbage (a few
    milliseconds: cheap enough after every slice of a stage running on threads).

    Returns
    -------
    bool
        As :func:`give_back`.
    """
    global _libc
    if _libc is None:
        try:
            lib = ctypes.CDLL("libc.so.6")
            _libc = lib if hasattr(lib, "malloc_trim") else False
        except OSError:            # pragma: no cover - not glibc
            _libc = False
    if _libc is False:             # pragma: no cover - not glibc
        return False
    _libc.malloc_trim(0)
    return True
