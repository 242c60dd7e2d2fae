"""Rendering any set of points on a plane the way slices are rendered (for patches and previews)."""

from __future__ import annotations

import numpy as np

from slicetrack.slicing import kernels
from slicetrack.slicing.params import RenderSpec

__all__ = ["render_plane_points"]


def render_plane_points(a: np.ndarray, b: np.ndarray, *, pixel: float, render: RenderSpec,
                        margin: int = 2) -> np.ndarray:
    """An 8-bit image of points given by their in-plane coordinates, cropped to their extent.

    Pixels follow the slicing contract: ``col = floor((a - a_min) / pixel)``,
    ``row = floor((b_max - b) / pixel)``, with ``a_min``/``b_max`` the points' extent widened by
    ``margin`` pixels, and grey levels by ``render`` exactly as :meth:`SliceResult.render`.

    Parameters
    ----------
    a, b : (n,) float
        In-plane coordinates (metres) along the image axes u and v.
    pixel : float
    render : RenderSpec
    margin : int
        Empty pixels kept around the points.

    Returns
    -------
    (h, w) uint8
        A ``(2 margin + 1) x (2 margin + 1)`` empty image when there is no point.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if len(a) == 0:
        return np.zeros((2 * margin + 1, 2 * margin + 1), dtype=np.uint8)
    a_min = a.min() - margin * pixel
    b_max = b.max() + margin * pixel
    col = np.floor((a - a_min) / pixel).astype(np.int64)
    row = np.floor((b_max - b) / pixel).astype(np.int64)
    width = int(col.max()) + 1 + margin
    height = int(row.max()) + 1 + margin
    flat = kernels.render_counts(row * width + col, width * height, render.lut())
    return flat.reshape(height, width)
