"""HOG-like gradient features of many windows at once, from integral images of orientation channels.

A slice (or a crop of it around a candidate region) is blurred, its gradients are binned into
``ORIENTATIONS`` unsigned orientation channels weighted by magnitude, plus one channel of the grey
level itself (slices are sparse: where the points are matters as much as their edges). The
integral image of each channel turns the feature of any cell of any window into four look-ups, so
a window's feature grid at any size costs the same. Each window's grid is normalised by its own
energy (a window-level version of HOG's block normalisation). The integrals can be kept at chosen
lines only (:meth:`Channels.integrals`): :mod:`~slicetrack.detection.tiles` keeps those a tile of
windows reads.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

__all__ = ["ORIENTATIONS", "CHANNELS", "Channels", "channels", "channel_integrals", "grid_edges", "grids_at"]

ORIENTATIONS = 9
CHANNELS = ORIENTATIONS + 1


@dataclass(frozen=True, eq=False)
class Channels:
    """The per-pixel inputs of the orientation channels of an image (13 bytes a pixel, and the image).

    Attributes
    ----------
    magnitude, fraction : (h, w) float32
        Gradient magnitude, and the share of it that goes to the next orientation bin.
    bin : (h, w) int8
        The lower of the two orientation bins a gradient is split between.
    grey : (h, w) float32
        The blurred grey level (the last channel).
    image : (h, w) uint8
        The image itself (the fern patches are means of its grey levels).
    """

    magnitude: np.ndarray
    fraction: np.ndarray
    bin: np.ndarray
    grey: np.ndarray
    image: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.magnitude.shape

    def integrals(self, origin: tuple[int, int] = (0, 0), *, rows: np.ndarray | None = None,
                  cols: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Integral images of the channels and of the raw grey level from ``origin`` = ``(x, y)``,
        at every row and column to the image's end, or at the lines ``rows`` and ``cols`` only
        (relative to the origin, increasing, from 0).

        Returns
        -------
        hog : (len(rows), len(cols), CHANNELS) float64
        grey : (len(rows), len(cols)) float64
            The values at the lines given are those of the full integrals, bit for bit (the running
            sums are the same); only the lines nobody reads are not kept (the grid of a strip 1900 px
            wide reads 24 rows of them, not 1500).
        """
        h, w = self.shape
        x0, y0 = int(origin[0]), int(origin[1])
        rows = np.arange(h - y0 + 1) if rows is None else rows
        cols = np.arange(w - x0 + 1) if cols is None else cols
        rows, cols = np.ascontiguousarray(rows, np.int64), np.ascontiguousarray(cols, np.int64)
        for lines, n in ((rows, h - y0), (cols, w - x0)):
            if not len(lines) or lines[0] != 0 or lines[-1] > n or (np.diff(lines) <= 0).any():
                raise ValueError("integral lines must start at 0, increase and stay within the image")
        return _integrals_at(self.magnitude, self.fraction, self.bin, self.grey, self.image, y0, x0, rows, cols)


def channels(image: np.ndarray, *, blur: float = 1.0, band: int = 256) -> Channels:
    """The orientation channels' inputs of an image (see :class:`Channels`).

    Parameters
    ----------
    image : (h, w) uint8
    blur : float
        Gaussian sigma before the gradients (points of a ring are a pixel apart).
    band : int
        Rows computed at once (with the few rows around them the filters reach, so the result is
        the whole image's, bit for bit); the float temporaries are a band's, not the image's.
    """
    raw = np.ascontiguousarray(image, dtype=np.uint8)
    h, w = raw.shape
    k = int(2 * round(3 * blur) + 1) if blur > 0 else 1
    halo = k // 2 + 1                                   # the blur's reach, and the Sobel's one row
    out = Channels(np.empty((h, w), np.float32), np.empty((h, w), np.float32), np.empty((h, w), np.int8),
                   np.empty((h, w), np.float32), raw)
    for a in range(0, max(h, 1), max(int(band), 1)):
        b = min(h, a + band)
        lo, hi = max(0, a - halo), min(h, b + halo)
        img = raw[lo:hi].astype(np.float32) / 255.0
        sm = cv2.GaussianBlur(img, (k, k), blur) if blur > 0 else img
        gx = cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=3)
        mag = gx * gx
        mag += gy * gy
        np.sqrt(mag, out=mag)
        t = np.arctan2(gy, gx)
        np.mod(t, np.pi, out=t)                                    # unsigned orientation
        np.divide(t, np.pi, out=t)
        t *= ORIENTATIONS
        fl = np.floor(t)
        t -= fl                                                    # the fraction, in place
        rows = slice(a - lo, a - lo + (b - a))
        out.magnitude[a:b] = mag[rows]
        out.fraction[a:b] = t[rows]
        out.bin[a:b] = fl[rows].astype(np.int8) % ORIENTATIONS
        out.grey[a:b] = sm[rows]
    return out


def channel_integrals(image: np.ndarray, *, blur: float = 1.0) -> np.ndarray:
    """(h + 1, w + 1, CHANNELS) float64 integral images of the orientation channels and the grey level.

    Parameters
    ----------
    image : (h, w) uint8
    blur : float
        Gaussian sigma before the gradients (points of a ring are a pixel apart).
    """
    return channels(image, blur=blur).integrals()[0]


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _integrals_at(mag, frac, b0, sm, image, y0, x0, rows, cols):  # pragma: no cover - compiled
    """Soft binning between the two nearest orientation bins, then the integral images of the
    channels and of the raw grey level from (y0, x0), in one compiled pass (float32 products,
    float64 running sums), kept at the given rows and columns (relative, increasing, from 0).

    A pixel adds to its column's sums of its two bins and of the grey level only: the other
    channels would add a zero, which leaves a sum of non-negative values as it is (the same sums
    bit for bit, 1.4x faster than adding all ten). The rows are summed across at the kept rows."""
    nr, nc = len(rows), len(cols)
    h, w = rows[-1], cols[-1]
    out = np.zeros((nr, nc, CHANNELS), np.float64)   # float64: sums of large crops stay exact
    grey = np.zeros((nr, nc), np.float64)
    col = np.zeros((w, CHANNELS), np.float64)        # running sums down each column
    gcol = np.zeros(w, np.float64)
    acc = np.zeros(CHANNELS, np.float64)
    one = np.float32(1.0)
    r = 1                                            # row 0 of an integral is zeros
    for i in range(h):
        yy = y0 + i
        for j in range(w):
            xx = x0 + j
            m, f = mag[yy, xx], frac[yy, xx]
            k0 = np.int64(b0[yy, xx])
            k1 = k0 + 1
            if k1 == ORIENTATIONS:
                k1 = 0
            col[j, k0] += np.float64(np.float32(m * (one - f)))
            col[j, k1] += np.float64(np.float32(m * f))
            col[j, ORIENTATIONS] += np.float64(sm[yy, xx])
            gcol[j] += np.float64(image[yy, xx])
        if rows[r] == i + 1:
            c = 1
            gacc = 0.0
            for k in range(CHANNELS):
                acc[k] = 0.0
            for j in range(w):
                gacc += gcol[j]
                for k in range(CHANNELS):
                    acc[k] = acc[k] + col[j, k]
                if c < nc and cols[c] == j + 1:
                    for k in range(CHANNELS):
                        out[r, c, k] = acc[k]
                    grey[r, c] = gacc
                    c += 1
            r += 1
            if r == nr:
                break
    return out, grey


def grid_edges(windows: np.ndarray, cells: tuple[int, int], *, shape: tuple[int, int], pad: int = 0,
               offset: tuple[int, int] = (0, 0), level: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Integral-image rows and columns of the cell edges of every window's grid.

    An edge is ``floor(x0 + t w + 0.5)``: half up, not numpy's half to even, so an edge does not
    move with the parity of the crop's offset (the trainer's crops and the detector's differ).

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
    level : int
        Snap the edges half up to the slice's lines at multiples of ``2**level`` (a tile's level,
        :mod:`~slicetrack.detection.tiles`; 0: not snapped).

    Returns
    -------
    ys : (n, rows + 2 pad + 1) int64
    xs : (n, cols + 2 pad + 1) int64
    """
    w = np.ascontiguousarray(windows, dtype=np.float64).reshape(-1, 4)
    H, W = shape
    return _grid_edges(w, int(cells[0]), int(cells[1]), int(pad), int(H), int(W), int(offset[0]), int(offset[1]),
                       int(level))


@numba.njit(cache=True, nogil=True)
def _grid_edges(w, nr, nc, pad, H, W, ox, oy, level):  # pragma: no cover - compiled
    n = w.shape[0]
    ys = np.empty((n, nr + 2 * pad + 1), np.int64)
    xs = np.empty((n, nc + 2 * pad + 1), np.int64)
    for i in range(n):
        _line_edges(w[i, 0] - 1 - ox, w[i, 2], nc, pad, W, ox, level, xs[i])
        _line_edges(w[i, 1] - 1 - oy, w[i, 3], nr, pad, H, oy, level, ys[i])
    return ys, xs


@numba.njit(cache=True, nogil=True)
def _line_edges(start, size, cells, pad, limit, origin, level, out):  # pragma: no cover - compiled
    """The edges of one window along one axis into ``out``: from ``start`` (in the crop), ``cells``
    cells over ``size`` pixels and ``pad`` more each side, clipped to ``[0, limit]`` and snapped half
    up to multiples of ``2**level`` of the slice (the crop starts at ``origin``)."""
    half = (1 << (level - 1)) if level > 0 else 0
    for j in range(cells + 2 * pad + 1):
        t = (j - pad) / cells
        e = np.int64(min(max(np.floor(start + t * size + 0.5), 0.0), float(limit)))
        if level:
            e = min(max((((e + origin) + half) >> level << level) - origin, 0), limit)
        out[j] = e


def grids_at(integrals: np.ndarray, ys: np.ndarray, xs: np.ndarray, py: np.ndarray | None = None,
             px: np.ndarray | None = None) -> np.ndarray:
    """Normalised cell means of every window from its cell edges.

    Parameters
    ----------
    integrals : (m, k, C)
        Integral images, or their rows and columns at some lines only.
    ys, xs : (n, R + 1), (n, C + 1) int
        Each window's cell edges as indices into the integral's rows and columns
        (:func:`grid_edges` for a whole integral).
    py, px : same shapes, optional
        The edges' pixel positions, for the cells' areas (``ys`` and ``xs`` themselves when None).

    Returns
    -------
    (n, R, C, C) float32
    """
    ys, xs = np.ascontiguousarray(ys, np.int64), np.ascontiguousarray(xs, np.int64)
    py = ys if py is None else np.ascontiguousarray(py, np.int64)
    px = xs if px is None else np.ascontiguousarray(px, np.int64)
    integrals = np.ascontiguousarray(integrals)
    for e, n in ((ys, integrals.shape[0]), (xs, integrals.shape[1])):
        if e.size and (e.min() < 0 or e.max() >= n):     # the compiled reads are not bounds-checked
            raise ValueError("a grid edge outside the integral image")
    return _grids(integrals, ys, xs, py, px)


@numba.njit(inline="always")
def _corners(integ, ys, xs, i, corner):  # pragma: no cover - compiled
    """Window ``i``'s cell corners (its edges ``ys[i]`` x ``xs[i]``) from the integral into ``corner``."""
    for r in range(ys.shape[1]):
        y = np.uintp(ys[i, r])
        for c in range(xs.shape[1]):
            x = np.uintp(xs[i, c])
            for k in range(integ.shape[2]):
                corner[r, c, k] = integ[y, x, np.uintp(k)]


@numba.njit(inline="always")
def _cell_mean(corner, r, c, k, area):  # pragma: no cover - compiled
    """Channel ``k``'s mean over cell (``r``, ``c``) from its four corners."""
    return (corner[r + 1, c + 1, k] - corner[r, c + 1, k] - corner[r + 1, c, k] + corner[r, c, k]) / area


@numba.njit(inline="always")
def _normalise(out, i, total):  # pragma: no cover - compiled
    norm = np.sqrt(total) + 1e-6
    for r in range(out.shape[1]):
        for c in range(out.shape[2]):
            for k in range(out.shape[3]):
                out[i, r, c, k] = out[i, r, c, k] / norm


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _grids(integ: np.ndarray, ys: np.ndarray, xs: np.ndarray, py: np.ndarray, px: np.ndarray) -> np.ndarray:
    """The cell means of every window from its cell edges, normalised per window (one compiled
    pass: the numpy gather of the same was 5x slower and held the whole (n, R, C, ch) corner array).

    Each window's (R + 1) x (C + 1) cell corners are read from the integral once and shared by the
    up to four cells that meet there (a quarter of the scattered reads of four per cell); a cell's
    area comes from its edges' pixel positions ``py``, ``px``. A window's energy is one chain of
    dependent additions in cell order, so two windows are done side by side, each in its own order
    (the same values bit for bit; 1.5-1.8x faster), and the corners are read through unsigned
    indices (no wrap-around test)."""
    n, nr1 = ys.shape
    nc1 = xs.shape[1]
    ch = integ.shape[2]
    out = np.empty((n, nr1 - 1, nc1 - 1, ch), np.float32)
    ca = np.empty((nr1, nc1, ch))
    cb = np.empty((nr1, nc1, ch))
    for i in range(0, n - 1, 2):
        j = i + 1
        _corners(integ, ys, xs, i, ca)
        _corners(integ, ys, xs, j, cb)
        ta = 0.0
        tb = 0.0
        for r in range(nr1 - 1):
            ha = py[i, r + 1] - py[i, r]
            hb = py[j, r + 1] - py[j, r]
            for c in range(nc1 - 1):
                aa = max(ha * (px[i, c + 1] - px[i, c]), 1)
                ab = max(hb * (px[j, c + 1] - px[j, c]), 1)
                for k in range(ch):
                    va = _cell_mean(ca, r, c, k, aa)
                    vb = _cell_mean(cb, r, c, k, ab)
                    out[i, r, c, k] = va
                    out[j, r, c, k] = vb
                    ta += va * va
                    tb += vb * vb
        _normalise(out, i, ta)
        _normalise(out, j, tb)
    if n % 2:
        i = n - 1
        _corners(integ, ys, xs, i, ca)
        total = 0.0
        for r in range(nr1 - 1):
            h = py[i, r + 1] - py[i, r]
            for c in range(nc1 - 1):
                area = max(h * (px[i, c + 1] - px[i, c]), 1)
                for k in range(ch):
                    v = _cell_mean(ca, r, c, k, area)
                    out[i, r, c, k] = v
                    total += v * v
        _normalise(out, i, total)
    return out
