"""HOG-like gradient features of many windows at once, from integral images of orientation channels.

A slice (or a crop of it around a candidate region) is blurred, its gradients are binned into
``ORIENTATIONS`` unsigned orientation channels weighted by magnitude, plus one channel of the grey
level itself (slices are sparse: where the points are matters as much as their edges). The
integral image of each channel turns the feature of any cell of any window into four look-ups, so
a window's feature grid at any size costs the same. Each window's grid is normalised by its own
energy (a window-level version of HOG's block normalisation).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

__all__ = ["ORIENTATIONS", "CHANNELS", "Channels", "channels", "channel_integrals", "grid_edges", "window_grids",
           "grids_at"]

ORIENTATIONS = 9
CHANNELS = ORIENTATIONS + 1


@dataclass(frozen=True, eq=False)
class Channels:
    """The per-pixel inputs of the orientation channels of an image (13 bytes a pixel).

    Attributes
    ----------
    magnitude, fraction : (h, w) float32
        Gradient magnitude, and the share of it that goes to the next orientation bin.
    bin : (h, w) int8
        The lower of the two orientation bins a gradient is split between.
    grey : (h, w) float32
        The blurred grey level (the last channel).
    """

    magnitude: np.ndarray
    fraction: np.ndarray
    bin: np.ndarray
    grey: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.magnitude.shape

    def integral(self, box: tuple[int, int, int, int] | None = None, *, rows: np.ndarray | None = None
                 ) -> np.ndarray:
        """Integral images of the channels over ``box`` = ``(x0, y0, x1, y1)`` (all the image when
        None), at every row, or at the integral rows ``rows`` only (sorted, within 0..y1 - y0).

        Returns
        -------
        (h + 1, w + 1, CHANNELS) float64, or (len(rows), w + 1, CHANNELS) with ``rows``
            The rows given are those of the full integral, bit for bit: the running sums are the
            same; only the rows nobody reads are not kept (a strip 1900 px wide needs 24 of them
            per window, not 1500).
        """
        h, w = self.shape
        x0, y0, x1, y1 = (0, 0, w, h) if box is None else (int(v) for v in box)
        if rows is None:
            rows = np.arange(y1 - y0 + 1, dtype=np.int64)
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        if len(rows) and (rows[0] < 0 or rows[-1] > y1 - y0 or (np.diff(rows) <= 0).any()):
            raise ValueError("integral rows must be increasing and within the box")
        return _integral_rows(self.magnitude, self.fraction, self.bin, self.grey, y0, x0, y1, x1, rows)


def channels(image: np.ndarray, *, blur: float = 1.0) -> Channels:
    """The orientation channels' inputs of an image (see :class:`Channels`).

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
    del img
    gx = cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=3)
    mag = gx * gx
    mag += gy * gy
    np.sqrt(mag, out=mag)
    b = np.arctan2(gy, gx)
    del gx, gy
    np.mod(b, np.pi, out=b)                                        # unsigned orientation
    np.divide(b, np.pi, out=b)
    b *= ORIENTATIONS
    fl = np.floor(b)
    b0 = (fl.astype(np.int8) % ORIENTATIONS).astype(np.int8)
    b -= fl                                                        # the fraction, in place
    return Channels(mag, b, b0, np.ascontiguousarray(sm, dtype=np.float32))


def channel_integrals(image: np.ndarray, *, blur: float = 1.0) -> np.ndarray:
    """(h + 1, w + 1, CHANNELS) float64 integral images of the orientation channels and the grey level.

    Parameters
    ----------
    image : (h, w) uint8
    blur : float
        Gaussian sigma before the gradients (points of a ring are a pixel apart).
    """
    return channels(image, blur=blur).integral()


@numba.njit(cache=True, nogil=True)
def _integral_rows(mag, frac, b0, sm, y0, x0, y1, x1, rows):  # pragma: no cover - compiled
    """Soft binning between the two nearest orientation bins, then the integral images over the box,
    in one compiled pass (float32 products, float64 running sums), keeping the rows asked for."""
    h, w = y1 - y0, x1 - x0
    out = np.zeros((len(rows), w + 1, CHANNELS), np.float64)   # float64: sums of large crops stay exact
    col = np.zeros((w, CHANNELS), np.float64)                   # running sums down each column
    one = np.float32(1.0)
    vals = np.zeros(CHANNELS, np.float32)
    r = 0
    while r < len(rows) and rows[r] == 0:                       # row 0 of an integral is zeros
        r += 1
    for i in range(h):
        if r == len(rows):
            break
        keep = rows[r] == i + 1
        for j in range(w):
            for k in range(CHANNELS):
                vals[k] = np.float32(0.0)
            m, f = mag[y0 + i, x0 + j], frac[y0 + i, x0 + j]
            k0 = b0[y0 + i, x0 + j]
            vals[k0] = m * (one - f)
            vals[(k0 + 1) % ORIENTATIONS] = vals[(k0 + 1) % ORIENTATIONS] + m * f
            vals[ORIENTATIONS] = sm[y0 + i, x0 + j]
            for k in range(CHANNELS):
                col[j, k] = col[j, k] + np.float64(vals[k])
                if keep:
                    out[r, j + 1, k] = out[r, j, k] + col[j, k]
        if keep:
            r += 1
    return out


def grid_edges(windows: np.ndarray, cells: tuple[int, int], *, shape: tuple[int, int], pad: int = 0,
               offset: tuple[int, int] = (0, 0)) -> tuple[np.ndarray, np.ndarray]:
    """Integral-image rows and columns of the cell edges of every window's grid.

    Parameters
    ----------
    windows : (n, 4)
        MOT boxes in the full slice.
    cells : (rows, cols)
    shape : (h, w)
        Of the image (or crop) the integral is made of; edges are clipped to it.
    pad : int
        Extra cells on every side (parts may move beyond the window).
    offset : (x, y)
        Where that crop starts in the slice (0-based).

    Returns
    -------
    ys : (n, rows + 2 pad + 1) int64
    xs : (n, cols + 2 pad + 1) int64
    """
    w = np.asarray(windows, dtype=np.float64).reshape(-1, 4)
    H, W = shape
    nr, nc = cells
    x0 = w[:, 0] - 1 - offset[0]
    y0 = w[:, 1] - 1 - offset[1]
    tx = (np.arange(-pad, nc + pad + 1) / nc)
    ty = (np.arange(-pad, nr + pad + 1) / nr)
    xs = np.clip(np.round(x0[:, None] + tx[None, :] * w[:, 2:3]), 0, W).astype(np.int64)
    ys = np.clip(np.round(y0[:, None] + ty[None, :] * w[:, 3:4]), 0, H).astype(np.int64)
    return ys, xs


def grids_at(integrals: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Normalised cell means of every window from its cell edges (:func:`grid_edges`) in an integral
    image (``ys`` index the integral's own rows), (n, len(ys) - 1, len(xs) - 1, C) float32."""
    return _grids(np.ascontiguousarray(integrals), np.ascontiguousarray(ys), np.ascontiguousarray(xs))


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
    shape = (integrals.shape[0] - 1, integrals.shape[1] - 1)
    ys, xs = grid_edges(windows, cells, shape=shape, pad=pad, offset=offset)
    return grids_at(integrals, ys, xs)


@numba.njit(cache=True, nogil=True)
def _grids(integ: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """The cell means of every window from its cell edges, normalised per window (one compiled
    pass: the numpy gather of the same was 5x slower and held the whole (n, R, C, ch) corner array).

    Each window's (R + 1) x (C + 1) cell corners are read from the integral once and shared by the
    up to four cells that meet there (a quarter of the scattered reads of four per cell), then the
    cells are the same four-term differences in the same order as before."""
    n, nr1 = ys.shape
    nc1 = xs.shape[1]
    ch = integ.shape[2]
    out = np.empty((n, nr1 - 1, nc1 - 1, ch), np.float32)
    corner = np.empty((nr1, nc1, ch))
    for i in range(n):
        for r in range(nr1):
            y = ys[i, r]
            for c in range(nc1):
                x = xs[i, c]
                for k in range(ch):
                    corner[r, c, k] = integ[y, x, k]
        total = 0.0
        for r in range(nr1 - 1):
            ya, yb = ys[i, r], ys[i, r + 1]
            for c in range(nc1 - 1):
                xa, xb = xs[i, c], xs[i, c + 1]
                area = max((yb - ya) * (xb - xa), 1)
                for k in range(ch):
                    v = (corner[r + 1, c + 1, k] - corner[r, c + 1, k] - corner[r + 1, c, k] + corner[r, c, k]) / area
                    out[i, r, c, k] = v
                    total += v * v
        norm = np.sqrt(total) + 1e-6
        for r in range(nr1 - 1):
            for c in range(nc1 - 1):
                for k in range(ch):
                    out[i, r, c, k] = out[i, r, c, k] / norm
    return out
