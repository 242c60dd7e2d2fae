"""Compiled loops of the slicer: bounds, per-frame counts, CSR fill and frame rendering.

Each loop reads the float32 xyz once, computes the (a, b, c) it needs in float64 and keeps no
per-point temporary, so slicing costs the output arrays and little more. Work is split into blocks
that run in parallel; blocks keep point order, so the indices of a frame come out ascending, and
:func:`order_by_row` then orders each frame by pixel row (ascending within a row), holding a copy of
the frames it is ordering up to a million points (the slicer's peak growth 1.37x -> 1.42x the xyz
array) and ordering larger ones in place: the recovery reads a box's points as one run of rows
instead of testing every point of its frame.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["abc_bounds", "frame_counts", "fill_frames", "order_by_row", "render_counts", "point_pixels", "n_blocks"]


def n_blocks(n: int) -> int:
    """Blocks for ``n`` points: a few per thread, none smaller than 64 k points."""
    return int(max(1, min(4 * numba.get_num_threads(), n // 65536)))


@numba.njit(inline="always")
def _frame(x, y, z, d0, d1, d2, c_min, interval, half_width, n_frames):  # pragma: no cover - compiled
    c = x * d0 + y * d1 + z * d2 - c_min
    k = np.int64(np.rint(c / interval))
    if k < 1 or k > n_frames or abs(c - k * interval) > half_width:
        return np.int64(0)
    return k


@numba.njit(inline="always")
def _pixel(x, y, z, basis, a_min, b_max, pixel):  # pragma: no cover - compiled
    """Column and row (floored, not clipped) of a point relative to the mapping's origin: the one
    formula of :func:`fill_frames` and :func:`point_pixels`."""
    a = x * basis[0, 0] + y * basis[0, 1] + z * basis[0, 2]
    b = x * basis[1, 0] + y * basis[1, 1] + z * basis[1, 2]
    return np.int64(np.floor((a - a_min) / pixel)), np.int64(np.floor((b_max - b) / pixel))


@numba.njit(parallel=True, cache=True, nogil=True)
def abc_bounds(xyz, basis, blocks):  # pragma: no cover - compiled
    """Min and max of (a, b, c) over the points.

    Parameters
    ----------
    xyz : (N, 3) float32
    basis : (3, 3) float64
        Rows u, v, d.
    blocks : int

    Returns
    -------
    (blocks, 6) float64
        Per block ``a_min, b_min, c_min, a_max, b_max, c_max``; reduce with min/max over blocks.
    """
    n = xyz.shape[0]
    out = np.empty((blocks, 6))
    for j in numba.prange(blocks):
        s = j * n // blocks
        e = (j + 1) * n // blocks
        lo0 = lo1 = lo2 = np.inf
        hi0 = hi1 = hi2 = -np.inf
        for p in range(s, e):
            x = np.float64(xyz[p, 0])
            y = np.float64(xyz[p, 1])
            z = np.float64(xyz[p, 2])
            a = x * basis[0, 0] + y * basis[0, 1] + z * basis[0, 2]
            b = x * basis[1, 0] + y * basis[1, 1] + z * basis[1, 2]
            c = x * basis[2, 0] + y * basis[2, 1] + z * basis[2, 2]
            lo0 = min(lo0, a)
            hi0 = max(hi0, a)
            lo1 = min(lo1, b)
            hi1 = max(hi1, b)
            lo2 = min(lo2, c)
            hi2 = max(hi2, c)
        out[j, 0] = lo0
        out[j, 1] = lo1
        out[j, 2] = lo2
        out[j, 3] = hi0
        out[j, 4] = hi1
        out[j, 5] = hi2
    return out


@numba.njit(parallel=True, cache=True, nogil=True)
def frame_counts(xyz, d, c_min, interval, half_width, n_frames, blocks):  # pragma: no cover - compiled
    """Points of each block in each frame.

    Returns
    -------
    (blocks, n_frames) int64
    """
    n = xyz.shape[0]
    counts = np.zeros((blocks, n_frames), dtype=np.int64)
    d0, d1, d2 = d[0], d[1], d[2]
    for j in numba.prange(blocks):
        s = j * n // blocks
        e = (j + 1) * n // blocks
        for p in range(s, e):
            k = _frame(np.float64(xyz[p, 0]), np.float64(xyz[p, 1]), np.float64(xyz[p, 2]),
                       d0, d1, d2, c_min, interval, half_width, n_frames)
            if k > 0:
                counts[j, k - 1] += 1
    return counts


@numba.njit(parallel=True, cache=True, nogil=True)
def fill_frames(xyz, basis, c_min, interval, half_width, n_frames, a_min, b_max, pixel, width, height,
                starts, index_offset, out_index, out_pixel):  # pragma: no cover - compiled
    """Write each in-frame point's index and linear pixel to its frame's slot.

    Parameters
    ----------
    starts : (blocks, n_frames) int64
        Where block ``j`` writes its first point of frame ``k + 1`` (consumed).
    index_offset : int
        Index of ``xyz[0]`` in the whole cloud (streaming).
    out_index : (M,) int32 or int64
        Point index into the cloud, frame-major.
    out_pixel : (M,) int32 or int64
        ``row * width + col`` of the point in its frame.
    """
    n = xyz.shape[0]
    blocks = starts.shape[0]
    d0, d1, d2 = basis[2, 0], basis[2, 1], basis[2, 2]
    for j in numba.prange(blocks):
        s = j * n // blocks
        e = (j + 1) * n // blocks
        pos = starts[j].copy()
        for p in range(s, e):
            x = np.float64(xyz[p, 0])
            y = np.float64(xyz[p, 1])
            z = np.float64(xyz[p, 2])
            k = _frame(x, y, z, d0, d1, d2, c_min, interval, half_width, n_frames)
            if k == 0:
                continue
            col, row = _pixel(x, y, z, basis, a_min, b_max, pixel)
            col = min(max(col, 0), width - 1)
            row = min(max(row, 0), height - 1)
            q = pos[k - 1]
            out_index[q] = p + index_offset
            out_pixel[q] = row * width + col
            pos[k - 1] = q + 1


#: a frame of more entries than this is ordered in place (a floor in a slab: 3.7 M points, whose
#: copies were 0.25 times the cloud's xyz array); smaller ones through a copy, in one pass
SORT_IN_PLACE = 1 << 20


@numba.njit(parallel=True, cache=True, nogil=True)
def order_by_row(offsets, indices, pixels, width, height):  # pragma: no cover - compiled
    """Order each frame's entries by pixel row, in place, keeping their order within a row (the
    frames run in parallel).

    A frame of up to :data:`SORT_IN_PLACE` entries goes through a counting sort into a copy of
    itself. A larger one whose indices ascend (as :func:`fill_frames` writes them) is permuted into
    its rows in place and each row then sorted by index, which is the same order without the copy;
    one whose indices do not ascend takes the copy too.

    Parameters
    ----------
    offsets : (L + 1,) int64
        Frame ``k`` (1-based) owns entries ``offsets[k - 1]:offsets[k]``.
    indices, pixels : (M,) int
        Point indices and their ``row * width + col`` (clipped to the image), reordered together.
    width, height : int
    """
    for k in numba.prange(offsets.shape[0] - 1):
        a, b = offsets[k], offsets[k + 1]
        if b - a < 2:
            continue
        starts = np.zeros(height + 1, np.int64)
        for q in range(a, b):
            starts[pixels[q] // width + 1] += 1
        for r in range(height):
            starts[r + 1] += starts[r]
        if b - a > SORT_IN_PLACE and _ascending(indices, a, b):
            _rows_in_place(indices, pixels, a, starts, width, height)
            continue
        idx = indices[a:b].copy()
        pix = pixels[a:b].copy()
        for q in range(b - a):
            r = pix[q] // width
            t = a + starts[r]
            indices[t] = idx[q]
            pixels[t] = pix[q]
            starts[r] += 1


@numba.njit(cache=True, nogil=True)
def _ascending(indices, a, b):  # pragma: no cover - compiled
    for q in range(a + 1, b):
        if indices[q] <= indices[q - 1]:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _rows_in_place(indices, pixels, a, starts, width, height):  # pragma: no cover - compiled
    """:func:`order_by_row` of one frame (from entry ``a``; ``starts`` its rows' cumulative counts)
    without a copy: each entry swapped into its row's next free slot (every entry moves at most
    once into place), then each row sorted by point index."""
    nxt = starts[:height].copy()
    for r in range(height):
        end = starts[r + 1]
        while nxt[r] < end:
            q = a + nxt[r]
            t = pixels[q] // width
            if t == r:
                nxt[r] += 1
            else:
                s = a + nxt[t]
                indices[q], indices[s] = indices[s], indices[q]
                pixels[q], pixels[s] = pixels[s], pixels[q]
                nxt[t] += 1
    for r in range(height):
        lo, hi = a + starts[r], a + starts[r + 1]
        if hi - lo < 2:
            continue
        order = np.argsort(indices[lo:hi])
        idx = indices[lo:hi][order]
        pix = pixels[lo:hi][order]
        indices[lo:hi] = idx
        pixels[lo:hi] = pix


@numba.njit(cache=True, nogil=True)
def point_pixels(xyz, idx, basis, a_min, b_max, pixel, col, row):  # pragma: no cover - compiled
    """The column and row of some points as :func:`fill_frames` computes them, not clipped.

    Parameters
    ----------
    xyz : (N, 3) float32 or float64
    idx : (n,) int
        The points, indices into ``xyz``.
    basis : (3, 3) float64
        Rows u, v and the slicing axis.
    col, row : (n,) int32
        Filled.
    """
    for i in range(idx.shape[0]):
        p = idx[i]
        c, r = _pixel(np.float64(xyz[p, 0]), np.float64(xyz[p, 1]), np.float64(xyz[p, 2]), basis, a_min, b_max,
                      pixel)
        col[i] = c
        row[i] = r


@numba.njit(cache=True, nogil=True)
def render_counts(pixels, n_pixels, lut):  # pragma: no cover - compiled
    """Grey image of one frame, flat.

    Parameters
    ----------
    pixels : (m,) int
        Linear pixel of each point of the frame.
    n_pixels : int
        ``width * height``.
    lut : (256,) uint8
        Grey level by point count (counts above 255 clip).

    Returns
    -------
    (n_pixels,) uint8
    """
    img = np.zeros(n_pixels, dtype=np.uint8)
    for p in pixels:
        if img[p] < 255:
            img[p] += 1
    for q in range(n_pixels):
        if img[q]:
            img[q] = lut[img[q]]
    return img
