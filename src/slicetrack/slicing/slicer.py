"""Cutting a cloud into slices (paper 4.1) in one pass per stage, not one pass per frame.

Three compiled passes over the points: the (a, b, c) bounds, the points per frame, and the fill of a
frame-major CSR (each in-frame point's index into the cloud and its pixel). Frames are rendered from
the CSR one at a time, so no stack of images is ever held. The same passes run over chunks of a
file too large for memory (:func:`slice_chunks`): the file is then read three times, and memory
holds only the CSR (8 bytes per point in a frame).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import numpy as np

from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.errors import EmptyCloudError, ParameterError
from slicetrack.slicing import kernels
from slicetrack.slicing.mapping import SliceMapping
from slicetrack.slicing.params import SliceParams

__all__ = ["SliceResult", "slice_cloud", "slice_chunks", "between_slices", "Progress"]

#: ``progress(stage, done, total)``: stage is "bounds", "count" or "fill"; done/total in points.
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True, eq=False)
class SliceResult:
    """A sliced cloud: the mapping and, per frame, its points and their pixels.

    Attributes
    ----------
    mapping : SliceMapping
    offsets : (L + 1,) int64
        Frame ``i`` (1-based) owns entries ``offsets[i - 1]:offsets[i]``.
    indices : (M,) int32 or int64
        Index of each in-frame point into the cloud as loaded (non-finite points dropped); within a
        frame by pixel row, ascending within a row.
    pixels : (M,) int32 or int64
        ``row * width + col`` of each in-frame point.
    """

    mapping: SliceMapping
    offsets: np.ndarray
    indices: np.ndarray
    pixels: np.ndarray

    @property
    def frames(self) -> int:
        """Number of frames L."""
        return self.mapping.frames

    @property
    def counts(self) -> np.ndarray:
        """(L,) int64 points per frame."""
        return np.diff(self.offsets)

    def _span(self, frame: int) -> slice:
        if not 1 <= frame <= self.frames:
            raise ParameterError(f"frame {frame}: the sequence has frames 1..{self.frames}")
        return slice(int(self.offsets[frame - 1]), int(self.offsets[frame]))

    def frame_indices(self, frame: int) -> np.ndarray:
        """Cloud indices of the points of frame ``frame`` (1-based), by pixel row (ascending within a
        row: :func:`~slicetrack.slicing.kernels.order_by_row`)."""
        return self.indices[self._span(frame)]

    def frame_pixels(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """``(cols, rows)`` of the points of frame ``frame``."""
        lin = self.pixels[self._span(frame)]
        return lin % self.mapping.width, lin // self.mapping.width

    def render(self, frame: int) -> np.ndarray:
        """The 8-bit slice image of frame ``frame``, shape (height, width)."""
        m = self.mapping
        flat = kernels.render_counts(self.pixels[self._span(frame)], m.width * m.height, m.render.lut())
        return flat.reshape(m.height, m.width)


def _index_dtype(n: int) -> type:
    return np.int32 if n < 2**31 - 1 else np.int64


def slice_chunks(
    chunks: Callable[[], Iterable[PointCloud]],
    *,
    params: SliceParams | None = None,
    progress: Progress | None = None,
    total: int | None = None,
    source: dict | None = None,
) -> SliceResult:
    """Slice a cloud given as a re-iterable stream of chunks sharing one origin.

    Parameters
    ----------
    chunks : callable returning an iterable of PointCloud
        Called once per pass (three times); every call must yield the same chunks in the same order.
    params : SliceParams, optional
        Defaults of paper 7.1.
    progress : callable, optional
        ``progress(stage, points_done, points_total)``.
    total : int, optional
        Points expected (for progress totals); the first pass counts them otherwise.
    source : dict, optional
        Recorded in the mapping (``path``, ``points``, ``hash``).

    Returns
    -------
    SliceResult

    Raises
    ------
    EmptyCloudError
        No point at all.
    ParameterError
        The cloud's extent along the axis is shorter than one interval (no frame).
    """
    params = params or SliceParams()
    u, v, d = params.basis
    basis = np.stack([u, v, d])

    # pass 1: bounds in (a, b, c)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    n_total, n_dropped, origin = 0, 0, None
    for part in chunks():
        n_dropped += part.dropped
        if origin is None:
            origin = part.origin
        elif not np.array_equal(origin, part.origin):
            raise ParameterError("chunks of one cloud must share one origin")
        if len(part):
            b = kernels.abc_bounds(part.xyz, basis, kernels.n_blocks(len(part)))
            lo = np.minimum(lo, b[:, :3].min(axis=0))
            hi = np.maximum(hi, b[:, 3:].max(axis=0))
        n_total += len(part)
        if progress:
            progress("bounds", n_total, total or n_total)
    if n_total == 0 or origin is None:
        raise EmptyCloudError(f"{(source or {}).get('path', 'cloud')}: no finite point to slice")
    source = {**(source or {}), "points": n_total, "dropped": n_dropped}
    mapping = SliceMapping.from_bounds(params, origin, lo, hi, source=source)
    L = mapping.frames
    if L < 1:
        raise ParameterError(
            f"{(source or {}).get('path', 'cloud')}: too small to slice: it spans {hi[2] - lo[2]:.4g} m along "
            f"the axis ({', '.join(f'{float(x):g}' for x in d)}), less than one interval ({params.interval:g} m)")

    # pass 2: points per frame, per block of each chunk (kept: a few kB per chunk)
    block_counts = []
    done = 0
    for part in chunks():
        block_counts.append(kernels.frame_counts(part.xyz, d, mapping.c_min, params.interval,
                                                 params.half_width, L, kernels.n_blocks(len(part))))
        done += len(part)
        if progress:
            progress("count", done, n_total)
    per_chunk = np.stack([bc.sum(axis=0) for bc in block_counts])   # (chunks, L)
    counts = per_chunk.sum(axis=0)
    offsets = np.zeros(L + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    m_total = int(offsets[-1])
    indices = np.empty(m_total, dtype=_index_dtype(n_total))
    pixels = np.empty(m_total, dtype=_index_dtype(mapping.width * mapping.height))

    # pass 3: fill, each chunk after the earlier chunks' points of the same frame
    before = offsets[:-1] + np.cumsum(per_chunk, axis=0) - per_chunk   # (chunks, L) chunk start slots
    done = 0
    for j, part in enumerate(chunks()):
        if j >= len(block_counts) or len(block_counts[j]) != kernels.n_blocks(len(part)):
            raise ParameterError("the chunk stream changed between passes")
        bc = block_counts[j]
        starts = before[j][None, :] + np.cumsum(bc, axis=0) - bc
        kernels.fill_frames(part.xyz, basis, mapping.c_min, params.interval, params.half_width, L,
                            mapping.a_min, mapping.b_max, params.pixel, mapping.width, mapping.height,
                            starts, done, indices, pixels)
        done += len(part)
        if progress:
            progress("fill", done, n_total)
    if done != n_total:
        raise ParameterError(f"the chunk stream changed between passes ({n_total:,} then {done:,} points)")
    kernels.order_by_row(offsets, indices, pixels, mapping.width, mapping.height)
    mapping = replace(mapping, counts=tuple(int(x) for x in counts))
    return SliceResult(mapping, offsets, indices, pixels)


def slice_cloud(
    cloud: PointCloud | np.ndarray,
    *,
    params: SliceParams | None = None,
    progress: Progress | None = None,
    source: dict | None = None,
) -> SliceResult:
    """Slice an in-memory cloud.

    Parameters
    ----------
    cloud : PointCloud or (N, 3) array
        A bare array is taken as absolute coordinates (non-finite rows dropped).
    params : SliceParams, optional
        Defaults of paper 7.1 (z axis, interval 0.1 m, half-width 0.035 m, 1 cm pixels).
    progress, source :
        As :func:`slice_chunks`.

    Returns
    -------
    SliceResult

    Examples
    --------
    >>> result = slice_cloud(read_cloud("plant.laz"), params=SliceParams(axis="x"))
    >>> image = result.render(1)
    """
    if not isinstance(cloud, PointCloud):
        cloud = PointCloud.from_absolute(np.asarray(cloud, dtype=np.float64))
    return slice_chunks(lambda: (cloud,), params=params, progress=progress, total=len(cloud), source=source)


def between_slices(xyz: np.ndarray, mapping: SliceMapping) -> tuple[np.ndarray, np.ndarray]:
    """The points no slice holds, gap by gap: a CSR like the slices' own.

    With the defaults of 7.1 (0.1 m apart, 0.035 m each side) 3 cm of every 10 cm along the axis
    lie between the slabs (20 % of medium plant 12's points; its floor is in a slab). A pipe's
    flange 4 cm long can sit almost wholly in a gap: on medium plant 12 at 3 % noise a slab caught
    6 points of one flange's ring and its gap 29 more. 3D recovery looks there for the rings that
    end a run (:meth:`~slicetrack.detection.track_fit.FramePoints.along`).

    Parameters
    ----------
    xyz : (N, 3) float32 or float64
        The cloud as sliced (relative to ``mapping.origin``).
    mapping : SliceMapping

    Returns
    -------
    offsets : (L + 1,) int64
        Gap ``g`` (1-based, between frames ``g`` and ``g + 1``; gap ``L`` lies past the last frame,
        up to where a frame ``L + 1`` would begin) owns entries ``offsets[g - 1]:offsets[g]``. The
        points below frame 1 and past gap ``L`` are in none. All empty when the slabs touch.
    indices : (M,) int32 or int64
        Point indices into ``xyz``, within a gap by pixel row (as a frame's), ascending within a row.
    """
    L = mapping.frames
    gap = mapping.interval / 2 - mapping.half_width
    n = len(xyz)
    if gap <= 0 or n == 0:
        return np.zeros(L + 1, np.int64), np.zeros(0, _index_dtype(n))
    xyz = np.ascontiguousarray(xyz)
    basis = np.stack([mapping.u, mapping.v, mapping.axis]).astype(np.float64)
    d = basis[2].copy()
    c0 = mapping.c_min + mapping.interval / 2          # gap g is centred half an interval past frame g
    # a point on a slab's edge is that slab's (|c - c_i| <= half_width there): the gaps keep it out
    half = np.nextafter(gap, 0.0)
    blocks = kernels.n_blocks(n)
    bc = kernels.frame_counts(xyz, d, c0, mapping.interval, half, L, blocks)
    offsets = np.zeros(L + 1, dtype=np.int64)
    np.cumsum(bc.sum(axis=0), out=offsets[1:])
    indices = np.empty(int(offsets[-1]), dtype=_index_dtype(n))
    pixels = np.empty(len(indices), dtype=_index_dtype(mapping.width * mapping.height))
    starts = offsets[:-1][None, :] + np.cumsum(bc, axis=0) - bc
    kernels.fill_frames(xyz, basis, c0, mapping.interval, half, L, mapping.a_min, mapping.b_max, mapping.pixel,
                        mapping.width, mapping.height, starts, 0, indices, pixels)
    kernels.order_by_row(offsets, indices, pixels, mapping.width, mapping.height)
    return offsets, indices
