"""A coarse voxel occupancy of the scene being laid out, so solids do not run through each other."""

from __future__ import annotations

import numpy as np

__all__ = ["Occupancy"]


class Occupancy:
    """Voxels of ``cell`` metres over the box ``lo``..``hi``; True where something already is.

    Parameters
    ----------
    lo, hi : (3,) array_like
        Scene bounds.
    cell : float
        Voxel size, metres.
    """

    def __init__(self, lo, hi, cell: float = 0.1) -> None:
        self.lo = np.asarray(lo, dtype=np.float64)
        self.hi = np.asarray(hi, dtype=np.float64)
        self.cell = float(cell)
        self.dims = np.maximum(1, np.ceil((self.hi - self.lo) / cell).astype(np.int64))
        self.grid = np.zeros(tuple(self.dims), dtype=bool)

    def _capsule_cells(self, p0, p1, radius: float) -> np.ndarray:
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        length = float(np.linalg.norm(p1 - p0))
        n = max(2, int(np.ceil(length / (self.cell / 2))) + 1)
        centres = p0 + np.linspace(0, 1, n)[:, None] * (p1 - p0)
        k = int(np.ceil(radius / self.cell))
        offs = np.arange(-k, k + 1)
        stencil = np.stack(np.meshgrid(offs, offs, offs, indexing="ij"), -1).reshape(-1, 3)
        stencil = stencil[np.linalg.norm(stencil, axis=1) * self.cell <= radius + self.cell * 0.5]
        base = np.floor((centres - self.lo) / self.cell).astype(np.int64)
        cells = (base[:, None, :] + stencil[None, :, :]).reshape(-1, 3)
        ok = np.all((cells >= 0) & (cells < self.dims), axis=1)
        return np.unique(cells[ok], axis=0)

    def capsule_free(self, p0, p1, radius: float) -> bool:
        """Whether a capsule of ``radius`` around the segment touches nothing marked."""
        cells = self._capsule_cells(p0, p1, radius)
        return not self.grid[cells[:, 0], cells[:, 1], cells[:, 2]].any()

    def mark_capsule(self, p0, p1, radius: float) -> None:
        """Mark the cells of a capsule."""
        cells = self._capsule_cells(p0, p1, radius)
        self.grid[cells[:, 0], cells[:, 1], cells[:, 2]] = True

    def _box_slices(self, lo, hi) -> tuple[slice, slice, slice]:
        a = np.clip(np.floor((np.asarray(lo, float) - self.lo) / self.cell).astype(int), 0, self.dims)
        b = np.clip(np.ceil((np.asarray(hi, float) - self.lo) / self.cell).astype(int), 0, self.dims)
        return tuple(slice(int(x), int(y)) for x, y in zip(a, b))  # type: ignore[return-value]

    def box_free(self, lo, hi) -> bool:
        """Whether the axis-aligned box touches nothing marked."""
        return not self.grid[self._box_slices(lo, hi)].any()

    def mark_box(self, lo, hi) -> None:
        """Mark an axis-aligned box."""
        self.grid[self._box_slices(lo, hi)] = True

    def inside(self, p, margin: float = 0.0) -> bool:
        """Whether ``p`` is at least ``margin`` inside the bounds."""
        p = np.asarray(p, float)
        return bool(np.all(p >= self.lo + margin) and np.all(p <= self.hi - margin))
