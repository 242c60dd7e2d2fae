"""Content hashes recorded as the ``source`` of what is derived from a file or an array."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

__all__ = ["file_hash", "array_hash"]


def file_hash(path: str | Path) -> str:
    """``"blake2b:<32 hex>"`` of a file's bytes, read in 8 MB blocks."""
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as f:
        while block := f.read(8 << 20):
            h.update(block)
    return "blake2b:" + h.hexdigest()


def array_hash(*arrays: np.ndarray) -> str:
    """``"blake2b:<32 hex>"`` of arrays' shapes, types and bytes (for clouds made in memory)."""
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.data)
    return "blake2b:" + h.hexdigest()
