"""HOG-like gradient features of many windows at once, from integral images of orientation channels.

A slice (or a crop of it around a candidate region) is blurred, its gradients are binned into
``ORIENTATIONS`` unsigned orientation channels weighted by magnitude, plus one channel of the grey
level itself (slices are sparse: where the points are matters as much as their edges). The
integral image of each channel turns the feature of any cell of any window into four look-ups, so
a window's feature grid at any size costs the same. Each window's grid is normalised by its own
energy (a window-level version of HOG's block normalisation).
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

__all__ = ["ORIENTATIONS", "CHANNELS", "channel_integrals", "window_grids"]

ORIENTATIONS = 9
CHANNELS = ORIENTATIONS + 1


def channel_integrals(image: np.ndarray, *, blur: float = 1.0) -> np.ndarray:
    """(h + 1, w + 1, CHANNELS) float64 integral images of the orientation channels and the grey level.

    Parameters
    ----------
    image : (h, w) uint8
    blur : float
        Gaussian sigma before the gradients (points of a ring are a pixel apart).
    """
    img = np.asarray(image, dtype=np.float32) / 255.0
    if blur > 0:
        k = int(2 * round(3 * blur) + 1)
        sm = cv2.GaussianBlur(img, (k, k), blur)
    else:
        sm = img
    gx = cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.sqrt(gx * gx + gy * gy)
    ang = np.mod(np.arctan2(gy, gx), np.pi)                       # unsigned orientation
    b = ang / np.pi * ORIENTATIONS
    b0 = np.floor(b).astype(np.int64) % ORIENTATIONS
    frac = (b - np.floor(b)).astype(np.float32)
    # soft binning between the two nearest orientation bins, then the integral images, in one
    # compiled pass (the same float32 products and float64 running sums as numpy's cumsum)
    return _integrals(mag.astype(np.float32), frac, b0, sm.astype(np.float32))


@numba.njit(cache=True, nogil=True)
def _integrals(mag, frac, b0, sm):  # pragma: no cover - compiled
    h, w = mag.shape
    out = np.zeros((h + 1, w + 1, CHANNELS), np.float64)   # float64: sums of large crops stay exact
    col = np.zeros((w, CHANNELS), np.float64)               # running sums down each column
    one = np.float32(1.0)
    vals = np.zeros(CHANNELS, np.float32)
    for i in range(h):
        for j in range(w):
            for k in range(CHANNELS):
                vals[k] = np.float32(0.0)
            k0 = b0[i, j]
            vals[k0] = mag[i, j] * (one - frac[i, j])
            vals[(k0 + 1) % ORIENTATIONS] = vals[(k0 + 1) % ORIENTATIONS] + mag[i, j] * frac[i, j]
            vals[ORIENTATIONS] = sm[i, j]
            for k in range(CHANNELS):
                col[j, k] = col[j, k] + np.float64(vals[k])
                out[i + 1, j + 1, k] = out[i + 1, j, k] + col[j, k]
    return out


def window_grids(integrals: np.ndarray, windows: np.ndarray, cells: tuple[int, int], *, pad: int = 0,
                 offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Per-cell channel sums of every window on a ``cells`` grid, normalised per window.

    Parameters
    ----------
    integrals : (h + 1, w + 1, C)
        :func:`channel_integrals` of the image (or of a crop).
    windows : (n, 4)
        MOT boxes in the full slice.
    cells : (rows, cols)
        Grid over the window.
    pad : int
        Extra cells on every side (parts may move beyond the window).
    offset : (x, y)
        Where the crop the integrals were made of starts in the slice (0-based).

    Returns
    -------
    (n, rows + 2 pad, cols + 2 pad, C) float32
    """
    w = np.asarray(windows, dtype=np.float64).reshape(-1, 4)
    H, W = integrals.shape[0] - 1, integrals.shape[1] - 1
    nr, nc = cells
    x0 = w[:, 0] - 1 - offset[0]
    y0 = w[:, 1] - 1 - offset[1]
    tx = (np.arange(-pad, nc + pad + 1) / nc)
    ty = (np.arange(-pad, nr + pad + 1) / nr)
    xs = np.clip(np.round(x0[:, None] + tx[None, :] * w[:, 2:3]), 0, W).astype(np.int64)
    ys = np.clip(np.round(y0[:, None] + ty[None, :] * w[:, 3:4]), 0, H).astype(np.int64)
    return _grids(np.ascontiguousarray(integrals), ys, xs)


@numba.njit(cache=True, nogil=True)
def _grids(integ: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """The cell means of every window from its cell edges, normalised per window (one compiled
    pass: the numpy gather of the same was 5x slower and held the whole (n, R, C, ch) corner array)."""
    n, nr1 = ys.shape
    nc1 = xs.shape[1]
    ch = integ.shape[2]
    out = np.empty((n, nr1 - 1, nc1 - 1, ch), np.float32)
    cell = np.empty(ch)
    for i in range(n):
        total = 0.0
        for r in range(nr1 - 1):
            ya, yb = ys[i, r], ys[i, r + 1]
            for c in range(nc1 - 1):
                xa, xb = xs[i, c], xs[i, c + 1]
                area = max((yb - ya) * (xb - xa), 1)
                for k in range(ch):
                    v = (integ[yb, xb, k] - integ[ya, xb, k] - integ[yb, xa, k] + integ[ya, xa, k]) / area
                    cell[k] = v
                    total += v * v
                for k in range(ch):
                    out[i, r, c, k] = cell[k]
        norm = np.sqrt(total) + 1e-6
        for r in range(nr1 - 1):
            for c in range(nc1 - 1):
                for k in range(ch):
                    out[i, r, c, k] = out[i, r, c, k] / norm
    return out
