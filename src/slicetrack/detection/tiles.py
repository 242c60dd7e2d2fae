"""Window features a tile at a time, from integral images kept at the lines each window reads.

The features of a window (its root and part grids, its fern patch) are cell sums over grids laid on
it, read from integral images at the cells' edges only. A window whose grid spans ``s`` pixels is
given a *level* ``l``: the smallest with ``s <= LEVEL_SPAN * 2**l``. At level ``l`` the cell edges are
snapped to the slice's lines at multiples of ``2**l`` pixels (DPM's feature pyramid, with the sums
pooled exactly: a coarse cell is the sum of its pixels, its mean divides by its true area). At
level 0, every window up to 256 px, nothing is snapped.

Windows are grouped into tiles by level and place (a square of ``TILE * 2**l`` pixels holds the
windows starting in it). A tile's integrals are kept only at the rows and columns its windows read:
at most ``TILE + LEVEL_SPAN`` of each, so the memory of a tile is bounded (about 25 MB at 88
bytes a kept point) however large the region, the slice or the windows. The whole slice's integrals
of a pipe rack (1900 x 1500 px, 10 channels in float64) were 230 MB.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from slicetrack.detection.hog import CHANNELS, Channels, grid_edges, grids_at
from slicetrack.detection.parts import PartLayout
from slicetrack.detection.windows import grow_windows, windows_of_keys

__all__ = ["LEVEL_SPAN", "TILE", "window_levels", "plan_tiles", "TileFeatures", "window_descriptors"]

#: the grid span (pixels) of the largest window read at full resolution; twice that is level 1, ...
LEVEL_SPAN = 256

#: side of the square (in pixels of its level) that groups the windows of one tile
TILE = 256


def _spans(fw: np.ndarray, layout: PartLayout) -> np.ndarray:
    fr, fc = layout.fine
    s = layout.max_shift
    return np.maximum(fw[:, 2] * (fc + 2 * s) / fc, fw[:, 3] * (fr + 2 * s) / fr)


def window_levels(fw: np.ndarray, layout: PartLayout) -> np.ndarray:
    """(n,) int64 level of each window (as its features see it: grown by the context), from the span
    of its padded part grid."""
    fw = np.asarray(fw, float).reshape(-1, 4)
    span = np.maximum(_spans(fw, layout), 1.0)
    return np.maximum(0, np.ceil(np.log2(span / LEVEL_SPAN) - 1e-9)).astype(np.int64)


def plan_tiles(fw: np.ndarray, levels: np.ndarray, *, offset: tuple[int, int] = (0, 0)) -> list[tuple[int, np.ndarray]]:
    """``[(level, index)]``: the windows of each tile, in a fixed order (by level, then by row and
    column of the tile their top-left corner lies in; by index within a tile).

    Parameters
    ----------
    fw : (n, 4)
        The windows as the features see them (grown by the context), MOT boxes in the slice.
    levels : (n,) int
        :func:`window_levels`.
    offset : (x, y)
        Where the crop the features are computed on starts in the slice.
    """
    fw = np.asarray(fw, float).reshape(-1, 4)
    return _split_tiles(_tile_keys(fw, np.asarray(levels, np.int64), offset))


#: bits of a tile's column and of its row in a tile key (level above them)
_KEY_BITS = 21


def _tile_keys(fw: np.ndarray, levels: np.ndarray, offset: tuple[int, int]) -> np.ndarray:
    """(n,) int64 key of each window's tile: level, tile row and tile column packed, so the keys'
    order is the plan's."""
    cell = TILE * (1 << levels)
    kx = np.floor(np.maximum(fw[:, 0] - 1 - offset[0], 0) / cell).astype(np.int64)
    ky = np.floor(np.maximum(fw[:, 1] - 1 - offset[1], 0) / cell).astype(np.int64)
    return (levels << (2 * _KEY_BITS)) | (ky << _KEY_BITS) | kx


def _split_tiles(key: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """:func:`plan_tiles` of the windows' tile keys (a stable sort: by index within a tile)."""
    if not len(key):
        return []
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    cut = np.flatnonzero(ordered[1:] != ordered[:-1]) + 1
    return [(int(key[idx[0]] >> (2 * _KEY_BITS)), idx) for idx in np.split(order, cut)]


@dataclass(frozen=True, eq=False)
class _Grid:
    """A grid's edges: lookup indices into the tile's kept lines and crop positions (for areas)."""

    yi: np.ndarray
    xi: np.ndarray
    py: np.ndarray
    px: np.ndarray


class TileFeatures:
    """The integrals of one tile, and the features of any of its windows.

    Parameters
    ----------
    channels : Channels
        Of the crop the features are computed on (with its raw ``image``).
    fw : (n, 4)
        The tile's windows as the features see them (grown by the context), MOT boxes in the slice.
    level : int
    layout : PartLayout
    patch_size : int
        Side of the fern patch.
    offset : (x, y)
        Where the crop starts in the slice.
    chunk : int
        Windows whose edges are computed at once while finding the lines (bounds that memory).
    """

    def __init__(self, channels: Channels, fw: np.ndarray, level: int, layout: PartLayout, patch_size: int, *,
                 offset: tuple[int, int] = (0, 0), chunk: int = 4096) -> None:
        self.ch = channels
        self.level = int(level)
        self.layout = layout
        self.patch_size = int(patch_size)
        self.offset = (int(offset[0]), int(offset[1]))
        H, W = channels.shape
        use_r = np.zeros(H + 1, bool)
        use_c = np.zeros(W + 1, bool)
        for a in range(0, len(fw), chunk):
            part = fw[a:a + chunk]
            for cells, pad in self._grids():
                py, px = self._edges(part, cells, pad)
                use_r[py.ravel()] = True
                use_c[px.ravel()] = True
        self.rows = np.flatnonzero(use_r)
        self.cols = np.flatnonzero(use_c)
        # where each kept line sits among them (np.searchsorted of a kept line, as a look-up)
        self._row_at = np.full(H + 1, -1, np.int64)
        self._row_at[self.rows] = np.arange(len(self.rows))
        self._col_at = np.full(W + 1, -1, np.int64)
        self._col_at[self.cols] = np.arange(len(self.cols))
        y0, x0 = int(self.rows[0]), int(self.cols[0])
        self.hog, self.grey = channels.integrals((x0, y0), rows=self.rows - y0, cols=self.cols - x0)

    @property
    def nbytes(self) -> int:
        return self.hog.nbytes + self.grey.nbytes

    def _grids(self) -> list[tuple[tuple[int, int], int]]:
        L = self.layout
        return [(L.root, 0), (L.fine, L.max_shift), ((self.patch_size, self.patch_size), 0)]

    def _edges(self, fw: np.ndarray, cells: tuple[int, int], pad: int) -> tuple[np.ndarray, np.ndarray]:
        """The grid's edges in the crop, snapped to the level's lines."""
        return grid_edges(fw, cells, shape=self.ch.shape, pad=pad, offset=self.offset, level=self.level)

    def _grid(self, fw: np.ndarray, cells: tuple[int, int], pad: int) -> _Grid:
        py, px = self._edges(fw, cells, pad)
        yi, xi = self._row_at[py], self._col_at[px]
        if len(yi) and (yi.min() < 0 or xi.min() < 0):
            raise ValueError("a grid edge outside the lines this tile keeps: its windows are not the tile's")
        return _Grid(yi, xi, py, px)

    def root(self, fw: np.ndarray) -> np.ndarray:
        """(n, R, C, CHANNELS) float32 normalised root grids."""
        g = self._grid(fw, self.layout.root, 0)
        return grids_at(self.hog, g.yi, g.xi, g.py, g.px)

    def fine(self, fw: np.ndarray) -> np.ndarray:
        """(n, 2R + 2 s, 2C + 2 s, CHANNELS) float32 normalised part grids (padded)."""
        L = self.layout
        g = self._grid(fw, L.fine, L.max_shift)
        return grids_at(self.hog, g.yi, g.xi, g.py, g.px)

    def patches(self, fw: np.ndarray) -> np.ndarray:
        """(n, size, size) float32 mean grey level of each cell of the fern patch."""
        g = self._grid(fw, (self.patch_size, self.patch_size), 0)
        c = self.grey[g.yi[:, :, None], g.xi[:, None, :]]
        sums = c[:, 1:, 1:] - c[:, :-1, 1:] - c[:, 1:, :-1] + c[:, :-1, :-1]
        area = (np.diff(g.py, axis=1)[:, :, None] * np.diff(g.px, axis=1)[:, None, :]).astype(np.float64)
        return (sums / np.maximum(area, 1.0)).astype(np.float32)


def tiles_of(channels: Channels, windows: np.ndarray, layout: PartLayout, patch_size: int, *,
             offset: tuple[int, int] = (0, 0), context: float = 0.0, chunk: int = 1 << 16
             ) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, TileFeatures]]:
    """``(index, w, fw, TileFeatures)`` of every tile of ``windows``, one tile's integrals alive at
    a time: the tile's windows' indices, the windows (MOT boxes in the slice) and those windows as
    the features see them, grown by ``context`` (:func:`~slicetrack.detection.windows.grow_windows`).

    ``windows`` are MOT boxes (n, 4), or the (n,) int64 keys of
    :func:`~slicetrack.detection.windows.region_windows` with ``keys=True``. Only a tile's boxes are
    held: the plan is made ``chunk`` windows at a time, so a region of millions of windows costs 8
    bytes a window here (16 with its keys), not the 64 of its boxes and their grown copies.
    """
    w = np.asarray(windows)
    boxes = windows_of_keys if w.ndim == 1 else (lambda x: np.asarray(x, float).reshape(-1, 4))
    key = np.empty(len(w), np.int64)
    for a in range(0, len(w), chunk):
        fw = grow_windows(boxes(w[a:a + chunk]), context)
        key[a:a + chunk] = _tile_keys(fw, window_levels(fw, layout), offset)
    plan = _split_tiles(key)
    del key                                 # the plan holds the windows' order: 8 bytes a window
    for level, idx in plan:
        tw = boxes(w[idx])
        fw = grow_windows(tw, context)
        yield idx, tw, fw, TileFeatures(channels, fw, level, layout, patch_size, offset=offset)


def window_descriptors(channels: Channels, fw: np.ndarray, layout: PartLayout, patch_size: int, *,
                       offset: tuple[int, int] = (0, 0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Root grids, padded part grids and fern patches of windows, in their order, as the cascade
    computes them (the trainer's examples).

    Parameters
    ----------
    channels : Channels
        Of the crop the windows lie in.
    fw : (n, 4)
        The windows as the features see them (grown by the context), MOT boxes in the slice.
    offset : (x, y)
        Where the crop starts in the slice.
    """
    fw = np.asarray(fw, float).reshape(-1, 4)
    fr, fc = layout.fine
    s = layout.max_shift
    root = np.zeros((len(fw), *layout.root, CHANNELS), np.float32)
    fine = np.zeros((len(fw), fr + 2 * s, fc + 2 * s, CHANNELS), np.float32)
    patch = np.zeros((len(fw), patch_size, patch_size), np.float32)
    for idx, _, tw, t in tiles_of(channels, fw, layout, patch_size, offset=offset):
        root[idx], fine[idx], patch[idx] = t.root(tw), t.fine(tw), t.patches(tw)
    return root, fine, patch
