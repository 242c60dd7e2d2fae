"""A cloud's points gathered by index without the temporaries numpy's fancy indexing makes.

The 3D recovery reads tracks of up to 800 000 points (a floor, a platform, a group of strips
joined) out of the float32 xyz array, and wants them as float64. ``np.asarray(xyz[idx],
np.float64)`` makes a float32 copy first and then the float64 one (36 bytes a point at once);
:func:`gather64` makes the float64 one directly. :func:`gathered_mean` gives the mean of those
points without any copy, the same value as numpy's ``mean(axis=0)`` of the float64 copy (for a
mean along the first axis of a C-ordered array numpy adds the rows one after the other, as the
compiled loop does; the tests check it bit for bit).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["gather64", "gathered_mean", "CHUNK"]

#: points a chunked pass over gathered points holds at once (1.5 MB of float64 coordinates)
CHUNK = 65536


def gather64(xyz: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``np.asarray(xyz[idx], dtype=np.float64)`` in one compiled pass.

    Parameters
    ----------
    xyz : (N, 3) float32 or float64
    idx : (n,) int
        Indices into ``xyz``, each in ``[0, N)`` (a negative one, or a boolean mask, is refused:
        the compiled loop takes them as they are).

    Returns
    -------
    (n, 3) float64
    """
    xyz, idx = _checked(xyz, idx)
    out = np.empty((len(idx), 3), np.float64)
    _gather(xyz, idx, out)
    return out


def gathered_mean(xyz: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(3,) float64: ``gather64(xyz, idx).mean(axis=0)``, bit for bit, without the copy (NaN for
    no point)."""
    xyz, idx = _checked(xyz, idx)
    if not len(idx):
        return np.full(3, np.nan)
    return _mean(xyz, idx)


def _checked(xyz: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cloud as it is (any strides: never a copy of it) and the indices, contiguous, checked."""
    xyz = np.asarray(xyz)
    idx = np.ascontiguousarray(idx)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"points of shape {xyz.shape}: expected (N, 3)")
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise TypeError(f"point indices of dtype {idx.dtype} and shape {idx.shape}: expected (n,) integers")
    if len(idx) and (int(idx.min()) < 0 or int(idx.max()) >= len(xyz)):
        raise IndexError("a point index outside the cloud")
    return xyz, idx


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _gather(xyz, idx, out):  # pragma: no cover - compiled
    for i in range(idx.shape[0]):
        j = idx[i]
        out[i, 0] = xyz[j, 0]
        out[i, 1] = xyz[j, 1]
        out[i, 2] = xyz[j, 2]


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _mean(xyz, idx):  # pragma: no cover - compiled
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for i in range(idx.shape[0]):
        j = idx[i]
        s0 += np.float64(xyz[j, 0])
        s1 += np.float64(xyz[j, 1])
        s2 += np.float64(xyz[j, 2])
    n = idx.shape[0]
    out = np.empty(3)
    out[0] = s0 / n
    out[1] = s1 / n
    out[2] = s2 / n
    return out
