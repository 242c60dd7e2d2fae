"""What lies just outside a window: the features that tell a whole ingredient from a piece of one.

A ground-truth box is the extent of its cylinder's points, so an isolated ingredient has empty
bands around its box; a window on a piece of a strip has the strip going on beyond one side, and a
window over two pipes is denser on the inside edges than a single pipe. Each feature is a count of
occupied pixels from an integral image (four look-ups), relative to the window's own density.
"""

from __future__ import annotations

import numpy as np

__all__ = ["context_features", "n_context"]

#: bands outside each side: 2 px, 10 % and 30 % of the window's size
_BANDS = (2.0, 0.1, 0.3)
#: bins of the profiles along the window's long side and across it
_ALONG, _ACROSS = 8, 6


def n_context(profiles: bool = True) -> int:
    """Number of context features."""
    return 5 + 4 * len(_BANDS) + 4 + ((_ALONG + _ACROSS) if profiles else 0)


def context_features(integral: np.ndarray, windows: np.ndarray, *, offset: tuple[int, int] = (0, 0),
                     profiles: bool = True) -> np.ndarray:
    """(n, n_context(profiles)) float64: log width, log height, log aspect, occupied share, log
    occupied count; per band and side (left, right, top, bottom) the density outside relative to the
    window's; the density of the 2 px inside each side, relative too; and with ``profiles`` the
    relative density of 8 bins along the window's long side and of 6 across it (is a strip whole
    along its box, or two half strips side by side?).

    Parameters
    ----------
    integral : (h + 1, w + 1)
        Integral image of the occupied pixels (of the slice, or of a crop starting at ``offset``).
    windows : (n, 4)
        MOT boxes in the slice.
    """
    w = np.asarray(windows, float).reshape(-1, 4)
    H, W = integral.shape[0] - 1, integral.shape[1] - 1
    x0, y0 = w[:, 0] - 1 - offset[0], w[:, 1] - 1 - offset[1]
    ww, hh = w[:, 2], w[:, 3]
    x1, y1 = x0 + ww, y0 + hh

    def count(xa, ya, xb, yb):
        xa, xb = np.clip(xa, 0, W).astype(np.int64), np.clip(xb, 0, W).astype(np.int64)
        ya, yb = np.clip(ya, 0, H).astype(np.int64), np.clip(yb, 0, H).astype(np.int64)
        return (integral[yb, xb] - integral[ya, xb] - integral[yb, xa] + integral[ya, xa]).astype(np.float64)

    inside = count(x0, y0, x1, y1)
    dens = inside / (ww * hh)
    rel = np.maximum(dens, 1e-6)
    feats = [np.log(ww), np.log(hh), np.log(ww / hh), dens, np.log1p(inside)]
    for b in _BANDS:
        bx = np.full(len(w), b) if b >= 1 else np.maximum(1.0, np.round(b * ww))
        by = np.full(len(w), b) if b >= 1 else np.maximum(1.0, np.round(b * hh))
        feats += [count(x0 - bx, y0, x0, y1) / (bx * hh) / rel, count(x1, y0, x1 + bx, y1) / (bx * hh) / rel,
                  count(x0, y0 - by, x1, y0) / (by * ww) / rel, count(x0, y1, x1, y1 + by) / (by * ww) / rel]
    e = 2.0
    feats += [count(x0, y0, x0 + e, y1) / (e * hh) / rel, count(x1 - e, y0, x1, y1) / (e * hh) / rel,
              count(x0, y0, x1, y0 + e) / (e * ww) / rel, count(x0, y1 - e, x1, y1) / (e * ww) / rel]
    if profiles:
        wide = ww >= hh
        for bins, across in ((_ALONG, False), (_ACROSS, True)):
            split_x = wide ^ across           # bins cut the window's width
            for k in range(bins):
                a, b = k / bins, (k + 1) / bins
                xa = np.where(split_x, x0 + np.floor(a * ww), x0)
                xb = np.where(split_x, x0 + np.floor(b * ww), x1)
                ya = np.where(split_x, y0, y0 + np.floor(a * hh))
                yb = np.where(split_x, y1, y0 + np.floor(b * hh))
                feats.append(count(xa, ya, xb, yb) / np.maximum((xb - xa) * (yb - ya), 1) / rel)
    return np.stack(feats, axis=1)
