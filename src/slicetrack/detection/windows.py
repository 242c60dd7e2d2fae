"""Scanning windows over a slice (paper 7.1: scale step 1.2, shifts of 5 % of the window).

Two ways to place them:

* ``"exhaustive"``, the faithful version: square windows from the minimum size (40 px in 7.1) up to
  the image, over the whole image.
* ``"regions"``, ours: slices are mostly empty, so windows are placed only inside candidate regions
  (the boxes of connected occupied pixels, grown by a margin), from a minimum size set in metres
  (a 0.03 m radius pipe leaves a 6 px ring at 1 cm pixels) up to the region, square and elongated
  (strips are long), and a window with fewer than ``min_occupied`` occupied pixels (an integral
  image tells in O(1)) is never produced.

Windows are (n, 4) arrays ``left, top, width, height`` in the MOT convention (``left = x0 + 1``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from slicetrack.errors import ParameterError

__all__ = ["WindowParams", "scan_windows", "region_windows", "candidate_regions", "occupancy_integral",
           "window_counts", "edge_support", "FAITHFUL_WINDOWS"]


@dataclass(frozen=True)
class WindowParams:
    """Where scanning windows go.

    Parameters
    ----------
    mode : {"regions", "exhaustive"}
    scale_step : float
        Ratio between consecutive window sizes (1.2).
    shift : float
        Step between windows, as a fraction of the window's width (height) (0.05).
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
        Occupied pixels closer than this join one candidate region (a dilation, pixels).
    """

    mode: str = "regions"
    scale_step: float = 1.2
    shift: float = 0.05
    min_size: float = 5.0
    max_size: float = 600.0
    aspects: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 0.5, 0.25, 0.125)
    margin: int = 2
    min_occupied: int = 3
    link: int = 3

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

    @classmethod
    def for_pixel(cls, pixel: float, *, min_radius: float = 0.03, max_extent: float = 6.0, **kw) -> "WindowParams":
        """Window sizes in metres: the smallest fits a pipe of ``min_radius`` (its ring is 2 r across),
        the largest ``max_extent`` metres."""
        return cls(min_size=max(3.0, 2 * min_radius / pixel * 0.8), max_size=max(8.0, max_extent / pixel), **kw)


#: The faithful configuration of the paper's 7.1.
FAITHFUL_WINDOWS = WindowParams(mode="exhaustive", min_size=40.0, max_size=4000.0, aspects=(1.0,), margin=0,
                                min_occupied=0)


def occupancy_integral(image: np.ndarray) -> np.ndarray:
    """(h + 1, w + 1) int32 integral image of the occupied (non-zero) pixels."""
    return cv2.integral((np.asarray(image) > 0).astype(np.uint8), sdepth=cv2.CV_32S)


def window_counts(integral: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Occupied pixels inside each window (MOT boxes), from an integral image."""
    w = np.asarray(windows)
    x0 = np.clip(np.floor(w[:, 0] - 1).astype(np.int64), 0, integral.shape[1] - 1)
    y0 = np.clip(np.floor(w[:, 1] - 1).astype(np.int64), 0, integral.shape[0] - 1)
    x1 = np.clip(x0 + np.round(w[:, 2]).astype(np.int64), 0, integral.shape[1] - 1)
    y1 = np.clip(y0 + np.round(w[:, 3]).astype(np.int64), 0, integral.shape[0] - 1)
    return integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]


def edge_support(integral: np.ndarray, windows: np.ndarray, *, band: float = 0.25) -> np.ndarray:
    """(n,) bool: whether each of a window's four edge bands (``band`` of its width or height) holds
    an occupied pixel.

    An ingredient's box is the extent of its points, so each of its sides touches one; a window
    overlapping it by IoU >= 0.5 keeps points near all four sides. On small-preset slices this
    drops 50-80 % of the region windows and keeps 61 of 62 ingredients that a window can cover.
    """
    w = np.asarray(windows, float)
    x, y, ww, hh = w[:, 0], w[:, 1], w[:, 2], w[:, 3]
    bw, bh = np.maximum(1, np.round(ww * band)), np.maximum(1, np.round(hh * band))
    bands = (np.stack([x, y, bw, hh], 1), np.stack([x + ww - bw, y, bw, hh], 1),
             np.stack([x, y, ww, bh], 1), np.stack([x, y + hh - bh, ww, bh], 1))
    ok = np.ones(len(w), bool)
    for b in bands:
        ok &= window_counts(integral, b) > 0
    return ok


def candidate_regions(image: np.ndarray, *, link: int = 3, min_pixels: int = 3) -> np.ndarray:
    """Tight boxes (x0, y0, x1, y1; 0-based, exclusive ends) of the occupied pixels of each group of
    connected pixels, pixels closer than ``link`` joining one group."""
    raw = np.asarray(image) > 0
    occ = raw.astype(np.uint8)
    if link > 1:
        occ = cv2.dilate(occ, np.ones((link, link), np.uint8))
    n, labels, _, _ = cv2.connectedComponentsWithStats(occ, connectivity=8)
    ys, xs = np.nonzero(raw)
    if not len(xs):
        return np.zeros((0, 4), dtype=np.int64)
    lab = labels[ys, xs]
    order = np.argsort(lab, kind="stable")
    lab, xs, ys = lab[order], xs[order], ys[order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    counts = np.diff(np.r_[starts, len(lab)])
    boxes = np.stack([np.minimum.reduceat(xs, starts), np.minimum.reduceat(ys, starts),
                      np.maximum.reduceat(xs, starts) + 1, np.maximum.reduceat(ys, starts) + 1], axis=1)
    return boxes[counts >= min_pixels].astype(np.int64)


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


def region_windows(image: np.ndarray, params: WindowParams) -> list[tuple[tuple[int, int, int, int], np.ndarray]]:
    """Windows grouped by the crop their features are computed on: ``[((x0, y0, x1, y1), windows)]``.

    The exhaustive mode gives one crop, the whole slice; the region mode one crop per candidate
    region, grown so every window and its part padding fit.
    """
    img = np.asarray(image)
    h, w = img.shape[:2]
    if params.mode == "exhaustive":
        parts = []
        for s in _sizes(params.min_size, min(params.max_size, min(w, h)), params.scale_step):
            for a in params.aspects:
                ww, wh = s * math.sqrt(a), s / math.sqrt(a)
                if ww <= w and wh <= h:
                    parts.append(_place(0, 0, w, h, ww, wh, params.shift))
        wins = _dedupe(np.concatenate(parts)) if parts else np.zeros((0, 4))
        return [((0, 0, w, h), wins)] if len(wins) else []
    out = []
    m = params.margin
    occ = occupancy_integral(img)
    for x0, y0, x1, y1 in candidate_regions(img, link=params.link, min_pixels=params.min_occupied):
        rw, rh = x1 - x0, y1 - y0
        own = min(max(rw / max(rh, 1), 1 / 400), 400)
        bx0, by0, bx1, by1 = max(0, x0 - m), max(0, y0 - m), min(w, x1 + m), min(h, y1 + m)
        parts = []
        for a in tuple(params.aspects) + ((own,) if not 1 / 8 <= own <= 8 else ()):
            top = min(params.max_size, 1.25 * max(rw / math.sqrt(a), rh * math.sqrt(a)))
            for s in _sizes(params.min_size, top, params.scale_step):
                ww, wh = s * math.sqrt(a), s / math.sqrt(a)
                if ww > 1.25 * rw + 2 or wh > 1.25 * rh + 2:
                    continue
                parts.append(_place(bx0, by0, bx1, by1, ww, wh, params.shift))
        if not parts:
            continue
        wins = _dedupe(np.concatenate(parts))
        if params.min_occupied > 0:
            wins = wins[window_counts(occ, wins) >= params.min_occupied]
        if not len(wins):
            continue
        # the crop: every window plus a third of its size (the parts' padding) on each side
        pad_x = int(np.ceil((wins[:, 2] / 3).max())) + 2
        pad_y = int(np.ceil((wins[:, 3] / 3).max())) + 2
        cx0, cy0 = max(0, int(wins[:, 0].min()) - 1 - pad_x), max(0, int(wins[:, 1].min()) - 1 - pad_y)
        cx1 = min(w, int((wins[:, 0] + wins[:, 2]).max()) + pad_x)
        cy1 = min(h, int((wins[:, 1] + wins[:, 3]).max()) + pad_y)
        out.append(((cx0, cy0, cx1, cy1), wins))
    return out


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
    groups = region_windows(image, params or WindowParams())
    return _dedupe(np.concatenate([wins for _, wins in groups])) if groups else np.zeros((0, 4))


def _dedupe(windows: np.ndarray) -> np.ndarray:
    """Distinct windows in (left, top, width, height) order: one sort of a packed key (np.unique on
    rows is several times slower)."""
    if not len(windows):
        return np.zeros((0, 4))
    v = windows.astype(np.int64)
    key = (((v[:, 0] << 16) | v[:, 1]) << 16 | v[:, 2]) << 16 | v[:, 3]
    key = np.sort(key)
    key = key[np.r_[True, key[1:] != key[:-1]]]
    mask = (1 << 16) - 1
    return np.stack([(key >> 48) & mask, (key >> 32) & mask, (key >> 16) & mask, key & mask], axis=1).astype(
        np.float64)
