"""A budget on the memory of work running at once on threads.

The proposals score two slices at once on two cores. Most of a slice's work holds little, but the
scoring of a pipe rack's region holds the channels of a crop covering most of the slice (13 bytes a
pixel), its windows' keys and plan (24 bytes a window) and a tile's integrals: 80-100 MiB on a
medium plant, so two rack slices side by side held as much as the cloud itself. The cascade scores
a region inside :meth:`MemoryGate.hold` with :func:`region_working_set`'s estimate, and the strip
stage of a slice with :func:`strip_working_set`'s: each starts beside the work of other threads only
while all of their estimates fit the budget. One always runs, so any budget makes progress, and the
proposals are the same whatever runs beside what.

The estimates are of the resident set, measured on medium plant 12 at 3 % noise (its floor lies in
a slab) with the heap given back before each: its regions' arrays, and the temporaries of the
gradients, the grids and the compiled stages that a trace of Python's allocations does not see
(the regions of eight slices held 1.09-1.41 times the estimate without it); the strip stage, ungated
before, 40-58 MB on a slice of 2.9 M pixels and 127 MB on the floor's (962 000 occupied pixels).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from slicetrack.errors import ParameterError

__all__ = ["MemoryGate", "region_working_set", "strip_working_set"]

#: bytes of a crop pixel's channels (magnitude, fraction, grey: float32; bin: int8; the image)
CHANNEL_BYTES = 13
#: bytes a crop pixel costs beside them while a region is scored: the temporaries of its gradients
#: and grids, unseen by a trace of Python's allocations (measured: 7-13 on the regions of eight slices)
SCRATCH_BYTES = 11
#: bytes a window costs while its region is scored: its key, its place in the tile plan and the
#: plan's sort (8 each)
WINDOW_BYTES = 24
#: bytes of a tile's integrals per pixel they span (10 float64 channels and the grey level), and the
#: most pixels a tile spans (TILE + LEVEL_SPAN square, at level 0)
TILE_BYTES = 88
TILE_SPAN = 512 * 512
#: the stage scores and feature grids of a chunk of windows (4096 root grids, 512 part grids)
CHUNK_BYTES = 12 * 2**20
CHUNK = 4096
#: bytes the strip stage costs a slice pixel (each direction's frame: the mask, its counts, the line
#: image and its labels) and an occupied pixel (its coordinates in each frame, its fragment's labels)
STRIP_PIXEL_BYTES = 20
STRIP_POINT_BYTES = 90


def region_working_set(crop_shape: tuple[int, int], windows: int) -> float:
    """Estimated bytes the cascade holds while it scores one region.

    Parameters
    ----------
    crop_shape : (h, w)
        The crop its features are computed on.
    windows : int
        Its windows that passed the occupancy tests.
    """
    px = float(crop_shape[0]) * float(crop_shape[1])
    return ((CHANNEL_BYTES + SCRATCH_BYTES) * px + WINDOW_BYTES * windows + TILE_BYTES * min(px, TILE_SPAN)
            + CHUNK_BYTES * min(1.0, windows / CHUNK))


def strip_working_set(image_shape: tuple[int, int], occupied: int) -> float:
    """Estimated bytes the strip stage holds on one slice.

    Parameters
    ----------
    image_shape : (h, w)
        The slice's.
    occupied : int
        Its occupied (non-zero) pixels.
    """
    return STRIP_PIXEL_BYTES * float(image_shape[0]) * float(image_shape[1]) + STRIP_POINT_BYTES * float(occupied)


class MemoryGate:
    """Work starts beside other work only while the estimated bytes of all of it fit ``budget``.

    Parameters
    ----------
    budget : float, optional
        Bytes; None: no limit (every item starts at once).
    """

    def __init__(self, budget: float | None = None) -> None:
        if budget is not None and not budget > 0:
            raise ParameterError(f"memory budget {budget}: must be positive")
        self.budget = budget
        self._cond = threading.Condition()
        self._held = 0.0
        self._running = 0
        self.waited = 0                     # items that had to wait for others to finish
        self.peak = 0.0                     # the most estimated bytes held at once

    @contextmanager
    def hold(self, cost: float) -> Iterator[None]:
        """Run the block once ``cost`` bytes fit beside what runs (at once when nothing does)."""
        cost = max(float(cost), 0.0)
        with self._cond:
            if self.budget is not None and self._running and self._held + cost > self.budget:
                self.waited += 1
                while self._running and self._held + cost > self.budget:
                    self._cond.wait()
            self._held += cost
            self._running += 1
            self.peak = max(self.peak, self._held)
        try:
            yield
        finally:
            with self._cond:
                self._held -= cost
                self._running -= 1
                self._cond.notify_all()
