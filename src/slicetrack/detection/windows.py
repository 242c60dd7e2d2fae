"""Scanning windows over a slice (paper 7.1: scale step 1.2, shifts of 5 % of the window).

Two ways to place them:

* ``"exhaustive"``, the faithful version: square windows from the minimum size (40 px in 7.1) up to
  the image, over the whole image.
* ``"regions"``, ours: slices are mostly empty, so windows are placed only inside candidate regions
  (the boxes of connected occupied pixels, grown by a margin), from a minimum size set in metres
  (a 0.03 m radius pipe leaves a 6 px ring at 1 cm pixels) up to the region, square and elongated
  (strips run to aspect 1:200 and more), and a window with fewer than ``min_occupied`` occupied
  pixels (an integral image tells in O(1)) is never produced. Isolated noise pixels are cleaned
  away first, and each window is then *snapped* to the extent of the occupied pixels inside it: a
  ground-truth box is the extent of its cylinder's points, so a window that holds one ingredient
  and nothing else becomes exactly its box, and the many windows that snap to the same box are
  scored once.

Windows are (n, 4) arrays ``left, top, width, height`` in the MOT convention (``left = x0 + 1``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, replace

import cv2
import numba
import numpy as np

from slicetrack.detection.components import label_components, pixel_boxes
from slicetrack.errors import ParameterError

__all__ = ["WindowParams", "scan_windows", "region_windows", "candidate_regions", "occupancy_integral",
           "window_counts", "edge_support", "occupied_windows", "windows_of_keys", "clean_occupancy", "snap_windows",
           "grow_windows", "feature_crop", "dedupe_windows", "plane_interior", "PLANE_BOX", "FAITHFUL_WINDOWS",
           "STRIP_ASPECTS"]

#: side, metres, of the box a surface seen face-on must fill for detection to place no window inside it
#: (:func:`plane_interior`; a detection option, ``--plane-box``: the models are trained on every window)
PLANE_BOX = 1.5

#: the narrowest window side, pixels (an ingredient under 3 px across does not count)
MIN_SIDE = 3.0

#: width / height ratios of the region mode: square, and elongated both ways up to 1:256 (strips)
STRIP_ASPECTS = tuple(float(2.0 ** k) for k in range(0, 9)) + tuple(float(2.0 ** -k) for k in range(1, 9))


@dataclass(frozen=True)
class WindowParams:
    """Where scanning windows go.

    Parameters
    ----------
    mode : {"regions", "exhaustive"}
    scale_step : float
        Ratio between consecutive window sizes (7.1: 1.2; the region mode 1.5).
    shift : float
        Step between windows, as a fraction of the window's width (height) (7.1: 0.05; the region
        mode 0.25). Snapped windows need no finer steps: on medium synthetic plants 1.5 and 0.25
        cover as many ingredients (IoU >= 0.5) as 1.2 and 0.05 with a sixth of the windows.
    min_size : float
        Smallest window side, pixels (``"exhaustive"``: 40 as in 7.1).
    max_size : float
        Largest window side, pixels.
    aspects : tuple of float
        Width / height ratios scanned (``(1.0,)``: square only).
    margin : int
        Pixels around a candidate region that windows may also cover.
    min_occupied : int
        A window covers at least this many occupied pixels.
    link : int
        Occupied pixels closer than this join one candidate region (a dilation, pixels); windows
        are scanned inside each.
    links : tuple of (int, int)
        Wider links, isotropic and along rows or columns (``(kx, ky)`` pixels): the box of each group
        they join is a window too (a strip broken by occlusion), and the union of the groups is the
        crop features are computed on.
    clean : int
        An occupied pixel needs this many occupied neighbours within 2 px to count for regions and
        snapping (0: every pixel counts).
    snap : bool
        Shrink every window to the extent of the occupied pixels inside it (region mode).
    context : float
        Features see the window grown by this fraction of its size on every side (whether a shape
        goes on beyond the window tells a whole strip from a piece of one; 0 in the faithful version).
    plane : int
        Side, pixels, of the box :func:`plane_interior` measures a surface seen face-on in (a floor or
        a deck lying in the slab); windows are not placed on its interior (0: off; region mode only).
        Detection sets it from :data:`PLANE_BOX` metres (:meth:`with_plane`).
    plane_share : float
        The share of that box a surface fills (after closing its gaps) for its pixels to be interior.
    """

    mode: str = "regions"
    scale_step: float = 1.5
    shift: float = 0.25
    min_size: float = 5.0
    max_size: float = 600.0
    aspects: tuple[float, ...] = STRIP_ASPECTS
    margin: int = 2
    min_occupied: int = 3
    link: int = 41
    links: tuple[tuple[int, int], ...] = ((7, 7), (15, 15), (31, 31), (61, 61), (31, 3), (3, 31), (61, 3), (3, 61), (121, 5), (5, 121))
    clean: int = 0
    snap: bool = True
    context: float = 0.25
    plane: int = 0
    plane_share: float = 0.7

    def __post_init__(self) -> None:
        if self.mode not in ("regions", "exhaustive"):
            raise ParameterError(f"window mode {self.mode!r}: expected regions or exhaustive")
        if not self.scale_step > 1:
            raise ParameterError(f"scale step {self.scale_step}: must exceed 1")
        if not 0 < self.shift <= 1:
            raise ParameterError(f"shift {self.shift}: must be within (0, 1]")
        if not 1 <= self.min_size <= self.max_size:
            raise ParameterError(f"window sizes {self.min_size}..{self.max_size}: need 1 <= min <= max")
        if not self.aspects or min(self.aspects) <= 0:
            raise ParameterError("aspects must be positive")
        if self.clean < 0 or not 0 <= self.context <= 2:
            raise ParameterError("clean >= 0 and context within [0, 2]")
        if self.plane < 0 or not 0.5 < self.plane_share <= 1:
            raise ParameterError(f"plane box {self.plane} px >= 0 (0: off) and its share {self.plane_share} "
                                 "within (0.5, 1]")

    @classmethod
    def for_pixel(cls, pixel: float, *, min_radius: float = 0.03, max_extent: float = 6.0, **kw) -> "WindowParams":
        """Window sizes in metres: the smallest fits a pipe of ``min_radius`` (its ring is 2 r across),
        the largest ``max_extent`` metres; the links are scaled from their 1 cm values."""
        kw.setdefault("link", max(1, round(cls.link * 0.01 / pixel)))
        if "links" not in kw:
            kw["links"] = tuple((max(1, round(kx * 0.01 / pixel)), max(1, round(ky * 0.01 / pixel)))
                                for kx, ky in cls.links)
        return cls(min_size=max(3.0, 2 * min_radius / pixel * 0.8), max_size=max(8.0, max_extent / pixel), **kw)

    def with_plane(self, box: float, pixel: float) -> "WindowParams":
        """These windows skipping the interior of surfaces that fill a ``box`` metre square (0: off)."""
        if not box >= 0:
            raise ParameterError(f"plane box {box} m: must be >= 0 (0: off)")
        return replace(self, plane=int(round(box / pixel)) if box > 0 else 0)


#: The faithful configuration of the paper's 7.1.
FAITHFUL_WINDOWS = WindowParams(mode="exhaustive", min_size=40.0, max_size=4000.0, aspects=(1.0,), margin=0,
                                min_occupied=0, clean=0, snap=False, context=0.0, scale_step=1.2, shift=0.05)


def clean_occupancy(image: np.ndarray, *, neighbours: int = 1) -> np.ndarray:
    """(h, w) uint8 mask of the occupied pixels that have at least ``neighbours`` occupied pixels
    within 2 px (isolated noise points go; a ring or strip of 20 points keeps every point)."""
    occ = (np.asarray(image) > 0).astype(np.uint8)
    if neighbours <= 0:
        return occ
    count = cv2.boxFilter(occ, cv2.CV_16U, (5, 5), normalize=False, borderType=cv2.BORDER_CONSTANT)
    return ((occ > 0) & (count >= 1 + neighbours)).astype(np.uint8)


def plane_interior(mask: np.ndarray, *, side: int, share: float = 0.7, close: int = 2) -> np.ndarray | None:
    """(h, w) bool: the occupied pixels inside a surface the slice sees face-on, or None when it has
    none (most slices).

    A floor or a deck that lies in the slab fills the slice around it; a ring or a strip does not. A
    pixel is interior when the occupancy, its gaps closed (dilated by ``close`` px: the points of a
    far floor are a speckle), fills ``share`` of the ``side`` x ``side`` box around it (pixels
    outside the slice count as empty). A strip fills at most its width over ``side``: at the default
    1.5 m box and 0.7 share, every strip narrower than 1 m keeps its pixels, and so does a band of
    ``side * (share - 0.5)`` px along a surface's edges and the shadows in it.

    Parameters
    ----------
    mask : (h, w) uint8
        Occupied pixels (0 or 1).
    side : int
        Box side, pixels.
    share : float
    close : int
    """
    m = np.asarray(mask, np.uint8)
    if side <= 0 or np.count_nonzero(m) < share * side * side / (2 * close + 1) ** 2:
        return None                                  # too few pixels to fill one box, even dilated
    if close > 0:
        m = cv2.dilate(m, np.ones((2 * close + 1, 2 * close + 1), np.uint8))
    filled = cv2.boxFilter(m, cv2.CV_32F, (int(side), int(side)), normalize=True,
                           borderType=cv2.BORDER_CONSTANT)
    inside = (filled >= share) & (np.asarray(mask) > 0)
    return inside if inside.any() else None


def _block(integral: np.ndarray, ya, yb, xa, xb) -> np.ndarray:
    return integral[yb, xb] - integral[ya, xb] - integral[yb, xa] + integral[ya, xa]


@numba.njit(cache=True, nogil=True)
def _first(ii, lo, hi, steps, kind, a, b, c, d):  # pragma: no cover - compiled
    """Smallest index in [lo, hi) where a monotone box test holds (the binary search of
    :func:`snap_windows`, one window at a time). ``kind``: 0 left, 1 right, 2 top, 3 bottom."""
    hi = hi - 1
    for _ in range(steps):
        if lo >= hi:
            break
        mid = (lo + hi) // 2
        if kind == 0:      # an occupied pixel in columns [a, mid]
            ok = ii[d, mid + 1] - ii[c, mid + 1] - ii[d, a] + ii[c, a] > 0
        elif kind == 1:    # nothing occupied in columns (mid, b)
            ok = ii[d, b] - ii[c, b] - ii[d, mid + 1] + ii[c, mid + 1] == 0
        elif kind == 2:    # an occupied pixel in rows [c, mid] of columns [a, b)
            ok = ii[mid + 1, b] - ii[c, b] - ii[mid + 1, a] + ii[c, a] > 0
        else:              # nothing occupied in rows (mid, d) of columns [a, b)
            ok = ii[d, b] - ii[mid + 1, b] - ii[d, a] + ii[mid + 1, a] == 0
        if ok:
            hi = mid
        else:
            lo = min(mid + 1, hi)
    return lo


@numba.njit(cache=True, nogil=True)
def _snap_kernel(ii, x0, y0, x1, y1, steps):  # pragma: no cover - compiled
    n = len(x0)
    left = np.empty(n, np.int64)
    right = np.empty(n, np.int64)
    top = np.empty(n, np.int64)
    bottom = np.empty(n, np.int64)
    for k in range(n):
        lf = _first(ii, x0[k], x1[k], steps, 0, x0[k], x1[k], y0[k], y1[k])
        rt = _first(ii, x0[k], x1[k], steps, 1, x0[k], x1[k], y0[k], y1[k])
        tp = _first(ii, y0[k], y1[k], steps, 2, lf, rt + 1, y0[k], y1[k])
        bt = _first(ii, y0[k], y1[k], steps, 3, lf, rt + 1, y0[k], y1[k])
        left[k], right[k], top[k], bottom[k] = lf, rt, tp, bt
    return left, top, right, bottom


def snap_windows(integral: np.ndarray, windows: np.ndarray, *, offset: tuple[int, int] = (0, 0)
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Shrink windows to the extent of the occupied pixels inside them.

    Four binary searches on an integral image (about 4 log2(size) look-ups a window), compiled.

    Parameters
    ----------
    integral : (h + 1, w + 1)
        :func:`occupancy_integral` of the (cleaned) occupancy of the slice or of a crop.
    windows : (n, 4)
        MOT boxes in the slice.
    offset : (x, y)
        Where the crop of ``integral`` starts in the slice.

    Returns
    -------
    snapped : (m, 4) float64
        MOT boxes of the windows that hold an occupied pixel.
    keep : (n,) bool
        Which windows those were.
    """
    w = np.asarray(windows, float).reshape(-1, 4)
    H, W = integral.shape[0] - 1, integral.shape[1] - 1
    x0 = np.clip(np.round(w[:, 0] - 1 - offset[0]).astype(np.int64), 0, W)
    y0 = np.clip(np.round(w[:, 1] - 1 - offset[1]).astype(np.int64), 0, H)
    x1 = np.clip(x0 + np.round(w[:, 2]).astype(np.int64), 0, W)
    y1 = np.clip(y0 + np.round(w[:, 3]).astype(np.int64), 0, H)
    keep = _block(integral, y0, y1, x0, x1) > 0
    x0, y0, x1, y1 = x0[keep], y0[keep], x1[keep], y1[keep]
    steps = int(np.ceil(np.log2(max(W, H, 2)))) + 1
    ii = np.ascontiguousarray(integral)           # int32 as it is: a slice's count fits, no copy
    left, top, right, bottom = _snap_kernel(ii, x0, y0, x1, y1, steps)
    out = np.stack([left + 1 + offset[0], top + 1 + offset[1], right - left + 1, bottom - top + 1], axis=1)
    return out.astype(np.float64), keep


def grow_windows(windows: np.ndarray, context: float) -> np.ndarray:
    """(n, 4) the windows grown by ``context`` of their width (height) on every side."""
    w = np.asarray(windows, float).reshape(-1, 4)
    if context <= 0:
        return w
    dx, dy = context * w[:, 2], context * w[:, 3]
    return np.stack([w[:, 0] - dx, w[:, 1] - dy, w[:, 2] + 2 * dx, w[:, 3] + 2 * dy], axis=1)


def feature_crop(windows: np.ndarray, shape: tuple[int, int], *, pad: float) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) 0-based crop of a slice of ``shape`` holding every window plus ``pad`` of its
    size on every side."""
    w = np.asarray(windows, float)
    return _crop(shape, w[:, 0].min(), w[:, 1].min(), (w[:, 0] + w[:, 2]).max(), (w[:, 1] + w[:, 3]).max(),
                 (w[:, 2] * pad).max(), (w[:, 3] * pad).max())


def _key_crop(keys: np.ndarray, shape: tuple[int, int], *, pad: float) -> tuple[int, int, int, int]:
    """:func:`feature_crop` of the windows of ``keys`` (n,), without making them."""
    return _crop(shape, *_key_extremes(np.ascontiguousarray(keys, np.int64), float(pad)))


def _crop(shape: tuple[int, int], x_min, y_min, x_max, y_max, pad_x, pad_y) -> tuple[int, int, int, int]:
    """The crop of :func:`feature_crop` from the windows' extremes: smallest left and top, largest
    right and bottom edge, largest padding across and down."""
    h, wd = shape
    px, py = int(np.ceil(pad_x)) + 2, int(np.ceil(pad_y)) + 2
    x0, y0 = max(0, int(np.floor(x_min)) - 1 - px), max(0, int(np.floor(y_min)) - 1 - py)
    return x0, y0, min(wd, int(np.ceil(x_max)) + px), min(h, int(np.ceil(y_max)) + py)


@numba.njit(cache=True, nogil=True)
def _key_extremes(key, pad):  # pragma: no cover - compiled
    """Smallest left and top, largest right and bottom edge, largest padding across and down."""
    x_min = y_min = np.inf
    x_max = y_max = pw = ph = -np.inf
    for i in range(len(key)):
        x, y, ww, wh = _key_box(key[i])
        x_min, y_min = min(x_min, x), min(y_min, y)
        x_max, y_max = max(x_max, x + ww), max(y_max, y + wh)
        pw, ph = max(pw, ww * pad), max(ph, wh * pad)
    return x_min, y_min, x_max, y_max, pw, ph


def occupancy_integral(image: np.ndarray) -> np.ndarray:
    """(h + 1, w + 1) int32 integral image of the occupied (non-zero) pixels."""
    return cv2.integral((np.asarray(image) > 0).astype(np.uint8), sdepth=cv2.CV_32S)


def window_counts(integral: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """(n,) occupied pixels inside each window (MOT boxes (n, 4); corners floored, sizes rounded,
    clipped to the image), from an integral image (h + 1, w + 1); of the integral's dtype."""
    w = np.ascontiguousarray(np.asarray(windows, np.float64).reshape(-1, 4))
    ii = np.ascontiguousarray(integral)
    out = np.empty(len(w), ii.dtype)
    _counts_kernel(ii, w, out)
    return out


@numba.njit(cache=True, nogil=True)
def _counts_kernel(ii, w, out):  # pragma: no cover - compiled
    for i in range(w.shape[0]):
        out[i] = _box_count(ii, w[i, 0], w[i, 1], w[i, 2], w[i, 3])


def edge_support(integral: np.ndarray, windows: np.ndarray, *, band: float = 0.25) -> np.ndarray:
    """(n,) bool: whether each of a window's four edge bands (``band`` of its width or height) holds
    an occupied pixel.

    An ingredient's box is the extent of its points, so each of its sides touches one; a window
    overlapping it by IoU >= 0.5 keeps points near all four sides. On small-preset slices this
    drops 50-80 % of the region windows and keeps 61 of 62 ingredients that a window can cover.
    """
    return occupied_windows(integral, windows, edges=True, band=band) == 2


def occupied_windows(integral: np.ndarray, windows: np.ndarray, *, share: tuple[float, float] = (-np.inf, np.inf),
                     edges: bool = False, band: float = 0.25) -> np.ndarray:
    """(n,) uint8: how far each window gets through the occupancy tests: 0 its occupied share
    (:func:`window_counts` over its area) lies outside ``share`` (inclusive bounds), 1 it lies
    inside, 2 inside and, with ``edges``, each edge band holds a pixel (:func:`edge_support`; 1 stays
    1 without ``edges``).

    ``windows`` are MOT boxes (n, 4), or the (n,) int64 keys :func:`region_windows` gives with
    ``keys=True``. One compiled pass without temporaries (the regions of a pipe-rack slice test
    millions of windows, and the array-at-a-time tests held about 100 bytes a window).
    """
    ii = np.ascontiguousarray(integral)
    lo, hi = float(share[0]), float(share[1])
    w = np.asarray(windows)
    if w.ndim == 1:
        out = np.empty(len(w), np.uint8)
        _occupied_keys_kernel(ii, np.ascontiguousarray(w, np.int64), lo, hi, bool(edges), float(band), out)
        return out
    w = np.ascontiguousarray(w, np.float64).reshape(-1, 4)
    out = np.empty(len(w), np.uint8)
    _occupied_kernel(ii, w, lo, hi, bool(edges), float(band), out)
    return out


def windows_of_keys(keys: np.ndarray) -> np.ndarray:
    """(n, 4) float64 MOT boxes of the (n,) int64 keys :func:`region_windows` gives with ``keys=True``."""
    return _from_keys(np.asarray(keys, np.int64))


@numba.njit(cache=True, nogil=True, inline="always")
def _key_box(k):  # pragma: no cover - compiled
    """The window (left, top, width, height) of one key of :func:`_window_keys`, as floats."""
    mask = (1 << 16) - 1
    return float((k >> 48) & mask), float((k >> 32) & mask), float((k >> 16) & mask), float(k & mask)


@numba.njit(cache=True, nogil=True, inline="always")
def _box_count(ii, x, y, ww, wh):  # pragma: no cover - compiled
    """:func:`window_counts` of one window, clipped the same way."""
    hmax, wmax = ii.shape[0] - 1, ii.shape[1] - 1
    x0 = min(max(int(np.floor(x - 1)), 0), wmax)
    y0 = min(max(int(np.floor(y - 1)), 0), hmax)
    x1 = min(max(x0 + int(np.rint(ww)), 0), wmax)
    y1 = min(max(y0 + int(np.rint(wh)), 0), hmax)
    return ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0]


@numba.njit(cache=True, nogil=True, inline="always")
def _occupied_one(ii, x, y, ww, wh, lo, hi, edges, band):  # pragma: no cover - compiled
    """:func:`occupied_windows` of one window."""
    frac = _box_count(ii, x, y, ww, wh) / (ww * wh)
    level = 1 if frac >= lo and frac <= hi else 0
    if level and edges:
        bw, bh = max(1.0, np.rint(ww * band)), max(1.0, np.rint(wh * band))
        if (_box_count(ii, x, y, bw, wh) > 0 and _box_count(ii, x + ww - bw, y, bw, wh) > 0
                and _box_count(ii, x, y, ww, bh) > 0 and _box_count(ii, x, y + wh - bh, ww, bh) > 0):
            level = 2
    return level


@numba.njit(cache=True, nogil=True)
def _occupied_kernel(ii, w, lo, hi, edges, band, out):  # pragma: no cover - compiled
    for i in range(w.shape[0]):
        out[i] = _occupied_one(ii, w[i, 0], w[i, 1], w[i, 2], w[i, 3], lo, hi, edges, band)


@numba.njit(cache=True, nogil=True)
def _occupied_keys_kernel(ii, key, lo, hi, edges, band, out):  # pragma: no cover - compiled
    for i in range(len(key)):
        x, y, ww, wh = _key_box(key[i])
        out[i] = _occupied_one(ii, x, y, ww, wh, lo, hi, edges, band)


def candidate_regions(image: np.ndarray, *, link: int | tuple[int, int] = 3, min_pixels: int = 3,
                      pixels: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Tight boxes (x0, y0, x1, y1; 0-based, exclusive ends) of the occupied pixels of each group of
    connected pixels, pixels closer than ``link`` joining one group.

    ``link`` may be a ``(kx, ky)`` pair: a wide, flat link joins the broken pieces of a strip along
    its length without joining it to its neighbours in a rack. ``pixels`` is ``np.nonzero(image)``
    when the caller has it (one slice is grouped at many links).
    """
    raw = np.asarray(image) > 0
    occ = raw.astype(np.uint8)
    kx, ky = (link, link) if np.isscalar(link) else (int(link[0]), int(link[1]))
    if kx > 1 or ky > 1:
        occ = cv2.dilate(occ, np.ones((max(ky, 1), max(kx, 1)), np.uint8))
    plain = kx <= 1 and ky <= 1
    n, labels, st = label_components(occ, stats=plain)
    if plain:                    # nothing dilated: the components' own boxes and areas, in label order
        st = st.astype(np.int64)
        boxes = np.stack([st[:, 0], st[:, 1], st[:, 0] + st[:, 2], st[:, 1] + st[:, 3]], axis=1)
        return boxes[st[:, 4] >= min_pixels]
    ys, xs = np.nonzero(raw) if pixels is None else pixels
    if not len(xs):
        return np.zeros((0, 4), dtype=np.int64)
    boxes, counts = pixel_boxes(labels, n, ys, xs)     # of the raw pixels, in label order
    return boxes[counts >= max(min_pixels, 1)]


def _sizes(lo: float, hi: float, step: float) -> np.ndarray:
    if hi < lo:
        return np.zeros(0)
    k = int(math.floor(math.log(hi / lo) / math.log(step) + 1e-9))
    return lo * step ** np.arange(k + 1)


def _place(x0: int, y0: int, x1: int, y1: int, ww: float, wh: float, shift: float) -> np.ndarray:
    """Windows of size ww x wh stepped by shift over the box (x0, y0)-(x1, y1) (0-based, exclusive)."""
    sx, sy = max(1.0, shift * ww), max(1.0, shift * wh)
    span_x, span_y = (x1 - x0) - ww, (y1 - y0) - wh
    xs = x0 + (np.arange(0, span_x + 1e-9, sx) if span_x > 0 else np.array([span_x / 2]))
    ys = y0 + (np.arange(0, span_y + 1e-9, sy) if span_y > 0 else np.array([span_y / 2]))
    gx, gy = np.meshgrid(np.round(xs), np.round(ys))
    n = gx.size
    return np.stack([gx.ravel() + 1, gy.ravel() + 1, np.full(n, round(ww)), np.full(n, round(wh))], axis=1)


@numba.njit(cache=True, nogil=True)
def _place_kernel(jobs, ii, min_occupied, out):  # pragma: no cover - compiled
    """Every window :func:`_place` would put for each job ``(x0, y0, x1, y1, ww, wh, shift)`` that
    holds at least ``min_occupied`` occupied pixels (counted as :func:`window_counts` does), written
    into ``out`` when it is large enough (else only counted). Returns (kept, placed)."""
    hmax, wmax = ii.shape[0] - 1, ii.shape[1] - 1
    kept = 0
    placed = 0
    for j in range(jobs.shape[0]):
        x0, y0, x1, y1, ww, wh, shift = jobs[j, 0], jobs[j, 1], jobs[j, 2], jobs[j, 3], jobs[j, 4], jobs[j, 5], \
            jobs[j, 6]
        sx, sy = max(1.0, shift * ww), max(1.0, shift * wh)
        span_x, span_y = (x1 - x0) - ww, (y1 - y0) - wh
        nx = int(np.ceil((span_x + 1e-9) / sx)) if span_x > 0 else 1
        ny = int(np.ceil((span_y + 1e-9) / sy)) if span_y > 0 else 1
        rw, rh = np.round(ww), np.round(wh)
        for iy in range(ny):
            gy = np.round(y0 + (iy * sy if span_y > 0 else span_y / 2))
            ya = min(max(int(gy), 0), hmax)
            yb = min(max(ya + int(rh), 0), hmax)
            for ix in range(nx):
                gx = np.round(x0 + (ix * sx if span_x > 0 else span_x / 2))
                placed += 1
                xa = min(max(int(gx), 0), wmax)
                xb = min(max(xa + int(rw), 0), wmax)
                if ii[yb, xb] - ii[ya, xb] - ii[yb, xa] + ii[ya, xa] >= min_occupied:
                    if kept < out.shape[0]:
                        out[kept, 0] = gx + 1
                        out[kept, 1] = gy + 1
                        out[kept, 2] = rw
                        out[kept, 3] = rh
                    kept += 1
    return kept, placed


def place_occupied(jobs: np.ndarray, integral: np.ndarray, min_occupied: int) -> tuple[np.ndarray, int]:
    """The windows of many :func:`_place` calls that hold ``min_occupied`` occupied pixels.

    Parameters
    ----------
    jobs : (n, 7) float64
        ``x0, y0, x1, y1, ww, wh, shift`` per call.
    integral : (h + 1, w + 1) int32
        :func:`occupancy_integral` of the slice.
    min_occupied : int

    Returns
    -------
    windows : (m, 4) float64
        MOT boxes, in placement order (duplicates kept).
    placed : int
        Windows placed before the occupancy test.
    """
    jobs = np.ascontiguousarray(jobs, np.float64).reshape(-1, 7)
    ii = np.ascontiguousarray(integral)
    out = np.empty((4096, 4), np.float64)
    kept, placed = _place_kernel(jobs, ii, int(min_occupied), out)
    if kept > len(out):                         # counted: run again into an array that fits
        out = np.empty((kept, 4), np.float64)
        _place_kernel(jobs, ii, int(min_occupied), out)
    return out[:kept], int(placed)


#: windows placed (before the occupancy test) per compiled pass of :func:`region_windows`
PLACE_BATCH = 1 << 18


def _job_batches(jobs: np.ndarray, limit: int) -> list[np.ndarray]:
    """Consecutive groups of placement jobs of at most ``limit`` placed windows each (a job larger
    than that is a group of its own)."""
    if not len(jobs):
        return []
    ww, wh, shift = jobs[:, 4], jobs[:, 5], jobs[:, 6]
    span_x, span_y = jobs[:, 2] - jobs[:, 0] - ww, jobs[:, 3] - jobs[:, 1] - wh
    nx = np.where(span_x > 0, np.ceil((span_x + 1e-9) / np.maximum(1.0, shift * ww)), 1)
    ny = np.where(span_y > 0, np.ceil((span_y + 1e-9) / np.maximum(1.0, shift * wh)), 1)
    out, start, total = [], 0, 0.0
    for j, n in enumerate((nx * ny).tolist()):
        if total and total + n > limit:
            out.append(jobs[start:j])
            start, total = j, 0.0
        total += n
    out.append(jobs[start:])
    return out


def region_windows(image: np.ndarray, params: WindowParams, *, stats: dict | None = None, keys: bool = False,
                   occupancy: np.ndarray | None = None) -> Iterator[tuple[tuple[int, int, int, int], np.ndarray]]:
    """Windows grouped by the crop their features are computed on: ``((x0, y0, x1, y1), windows)``
    per crop, made as they are asked for (one crop's windows alive at a time; a rack's are up to
    200 MB as (n, 4) float64, so with ``keys`` they come as (n,) int64 packed keys, 8 bytes a
    window, in the same order: :func:`windows_of_keys` makes the boxes).

    ``stats["placed"]`` (when given) adds up the windows placed (before the occupancy test,
    snapping and deduplication; a window placed twice counts twice).

    The exhaustive mode gives one crop, the whole slice; the region mode one crop per candidate
    region, grown so every window and its part padding fit. ``occupancy`` is the slice's
    :func:`occupancy_integral` when the caller has it (read only when ``params.clean`` is 0 and the
    slice has no :func:`plane_interior`: then it is that of the occupancy the windows are placed on;
    a slice's is 4 bytes a pixel).
    """
    img = np.asarray(image)
    h, w = img.shape[:2]
    if params.mode == "exhaustive":
        parts = []
        for s in _sizes(params.min_size, min(params.max_size, min(w, h)), params.scale_step):
            for a in params.aspects:
                ww, wh = s * math.sqrt(a), s / math.sqrt(a)
                if ww <= w and wh <= h and min(ww, wh) >= MIN_SIDE:
                    parts.append(_place(0, 0, w, h, ww, wh, params.shift))
        found = _window_keys(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
        if stats is not None:
            stats["placed"] = stats.get("placed", 0) + len(found)
        if len(found):
            yield (0, 0, w, h), (found if keys else _from_keys(found))
        return
    m = params.margin
    mask = clean_occupancy(img, neighbours=params.clean)
    own = params.clean > 0                 # the windows' occupancy is not the slice's
    interior = plane_interior(mask, side=params.plane, share=params.plane_share) if params.plane else None
    if interior is not None:             # no window is placed on a floor's interior, nor snapped to it
        mask[interior] = 0
        own, interior = True, None
    occ = occupancy_integral(mask) if occupancy is None or own else occupancy
    pixels = np.nonzero(mask)
    inner = candidate_regions(mask, link=params.link, min_pixels=params.min_occupied, pixels=pixels)
    # groups of joined boxes at every link; the widest links give the crops features are computed on
    joined = [candidate_regions(mask, link=k, min_pixels=params.min_occupied, pixels=pixels) for k in params.links]
    outer = _merge_boxes(np.concatenate(joined + [inner])) if len(inner) else inner
    lo, hi = min(params.aspects), max(params.aspects)
    comps = np.concatenate(joined) if joined else np.zeros((0, 4), np.int64)
    for ox0, oy0, ox1, oy1 in outer:
        within = lambda b: (b[:, 0] >= ox0) & (b[:, 1] >= oy0) & (b[:, 2] <= ox1) & (b[:, 3] <= oy1)  # noqa: E731
        parts, jobs = [], []
        for x0, y0, x1, y1 in inner[within(inner)]:
            rw, rh = x1 - x0, y1 - y0
            own = min(max(rw / max(rh, 1), 1 / 400), 400)
            bx0, by0, bx1, by1 = max(0, x0 - m), max(0, y0 - m), min(w, x1 + m), min(h, y1 + m)
            for a in tuple(params.aspects) + ((own,) if not lo <= own <= hi else ()):
                top = min(params.max_size, 1.25 * max(rw / math.sqrt(a), rh * math.sqrt(a)))
                for s in _sizes(params.min_size, top, params.scale_step):
                    ww, wh = s * math.sqrt(a), s / math.sqrt(a)
                    if ww > 1.25 * rw + 2 or wh > 1.25 * rh + 2 or min(ww, wh) < MIN_SIDE:
                        continue
                    jobs.append((bx0, by0, bx1, by1, ww, wh, params.shift))
        placed = 0

        def distinct(wins: np.ndarray) -> np.ndarray:
            """The sorted keys of the distinct (snapped) windows: 8 bytes a window, not 32."""
            if params.snap and len(wins):
                wins = snap_windows(occ, dedupe_windows(wins))[0]
            return _window_keys(wins)

        # placed and tested in compiled passes (most windows hold nothing), a batch of jobs at a
        # time: a batch's windows are snapped and deduplicated before the next is placed, so the
        # memory is the distinct windows', not the millions placed (the set is the same)
        for batch in _job_batches(np.asarray(jobs, np.float64).reshape(-1, 7), PLACE_BATCH):
            got, n = place_occupied(batch, occ, params.min_occupied)
            placed += n
            parts.append(distinct(got))
        got = batch = None                  # not held while the caller scores this region
        c = comps[within(comps)]
        if len(c):   # the joined groups' own boxes are windows too
            own_boxes = np.stack([c[:, 0] + 1, c[:, 1] + 1, c[:, 2] - c[:, 0], c[:, 3] - c[:, 1]], axis=1)
            placed += len(own_boxes)
            if params.min_occupied > 0:
                own_boxes = own_boxes[window_counts(occ, own_boxes) >= params.min_occupied]
            parts.append(distinct(own_boxes.astype(np.float64)))
        if stats is not None:
            stats["placed"] = stats.get("placed", 0) + placed
        if not parts:
            continue
        found = _distinct_keys(np.concatenate(parts))
        del parts
        # the narrow side in one compiled pass: the shifts and masks of the whole key array held
        # three copies of it (a floor's slice: 10 M windows, 2.1 times the cloud's xyz array)
        found = found[_keys_at_least(found, min(MIN_SIDE, params.min_size))]
        if params.snap and len(found) and params.min_occupied > 0:
            found = found[_key_counts(occ, found) >= params.min_occupied]
        if not len(found):
            continue
        # the crop: every window, its context and the parts' padding (a third of its size) on each
        # side; the windows handed over (popped: this frame keeps no reference while the caller
        # filters them)
        crop = _key_crop(found, (h, w), pad=params.context + 1 / 3)
        found = [found if keys else _from_keys(found)]
        yield crop, found.pop()


def _merge_boxes(boxes: np.ndarray) -> np.ndarray:
    """Union boxes (x0, y0, x1, y1) until none overlaps another (the outer regions)."""
    b = np.asarray(boxes, np.int64)
    while True:
        n = len(b)
        canvas_w = int(b[:, 2].max()) + 1
        canvas_h = int(b[:, 3].max()) + 1
        mask = np.zeros((canvas_h, canvas_w), np.uint8)
        for x0, y0, x1, y1 in b:
            mask[y0:y1, x0:x1] = 1
        merged = candidate_regions(mask, link=1, min_pixels=1)
        if len(merged) == n:
            return merged
        b = merged


def scan_windows(image: np.ndarray, params: WindowParams | None = None) -> np.ndarray:
    """Every scanning window of a slice.

    Parameters
    ----------
    image : (h, w) uint8
    params : WindowParams

    Returns
    -------
    (n, 4) float64
        MOT boxes, duplicates removed.
    """
    groups = list(region_windows(image, params or WindowParams()))
    return dedupe_windows(np.concatenate([wins for _, wins in groups])) if groups else np.zeros((0, 4))


def dedupe_windows(windows: np.ndarray) -> np.ndarray:
    """Distinct windows in (left, top, width, height) order: one sort of a packed key (np.unique on
    rows is several times slower)."""
    return _from_keys(_window_keys(windows))


def _window_keys(windows: np.ndarray) -> np.ndarray:
    """(m,) int64 sorted distinct keys of integer windows (16 bits a coordinate)."""
    if not len(windows):
        return np.zeros(0, np.int64)
    v = windows.astype(np.int64)
    return _distinct_keys((((v[:, 0] << 16) | v[:, 1]) << 16 | v[:, 2]) << 16 | v[:, 3])


def _distinct_keys(key: np.ndarray) -> np.ndarray:
    key = np.sort(key)
    return key[np.r_[True, key[1:] != key[:-1]]] if len(key) else key


def _from_keys(key: np.ndarray) -> np.ndarray:
    """(m, 4) float64 windows of keys (m,) (:func:`_window_keys`), written straight from them (the
    column-at-a-time version held 72 bytes a window)."""
    out = np.empty((len(key), 4), np.float64)
    if len(key):
        _keys_kernel(np.ascontiguousarray(key, np.int64), out)
    return out


def _keys_at_least(key: np.ndarray, side: float) -> np.ndarray:
    """(m,) bool: whether the narrow side of each window of keys (m,) (:func:`_window_keys`) is at
    least ``side`` pixels."""
    out = np.empty(len(key), np.bool_)
    _keys_at_least_kernel(np.ascontiguousarray(key, np.int64), float(side), out)
    return out


@numba.njit(cache=True, nogil=True)
def _keys_at_least_kernel(key, side, out):  # pragma: no cover - compiled
    for i in range(len(key)):
        _, _, ww, wh = _key_box(key[i])
        out[i] = min(ww, wh) >= side


def _key_counts(integral: np.ndarray, key: np.ndarray) -> np.ndarray:
    """(m,) :func:`window_counts` of the windows of keys (m,), without making the windows."""
    ii = np.ascontiguousarray(integral)
    out = np.empty(len(key), ii.dtype)
    _key_counts_kernel(ii, np.ascontiguousarray(key, np.int64), out)
    return out


@numba.njit(cache=True, nogil=True)
def _key_counts_kernel(ii, key, out):  # pragma: no cover - compiled
    for i in range(len(key)):
        x, y, ww, wh = _key_box(key[i])
        out[i] = _box_count(ii, x, y, ww, wh)


@numba.njit(cache=True, nogil=True)
def _keys_kernel(key, out):  # pragma: no cover - compiled
    for i in range(len(key)):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = _key_box(key[i])


