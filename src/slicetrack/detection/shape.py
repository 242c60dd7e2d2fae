"""The shape of the occupied pixels inside a window: is it one ring arc, or one strip?

An invariant ingredient is an arc of a circle whose extent is the window; a variant one is a strip
along the window's long side, two thin lines near its long edges or a filled band. These features
measure that directly on the window's occupied pixels, so they mean the same thing at every window
size and in every scene (the appearance features of the cascade are learnt from the training
scenes' pipes and generalise less well to unseen radii and neighbourhoods):

* a circle fitted to the pixels (algebraic fit of Kasa, then refitted on its inliers): its radius and
  centre relative to the window, the share of pixels on it, the RMS distance from it, how much of
  the circle the pixels cover and the largest gap, and how far the inliers' extent fills the window;
* a principal-axis fit: the ratio of the axes and how well the major axis runs along the window;
* the profile across the long side (pixels near the long edges, in the middle) and how much of the
  long side is covered.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["SHAPE_FEATURES", "shape_features"]

#: names of the columns of :func:`shape_features`
SHAPE_FEATURES = (
    "log_pixels", "circle_radius", "circle_cx", "circle_cy", "circle_inliers", "circle_rms", "circle_cover",
    "circle_gap", "arc_fill_x", "arc_fill_y", "circle_outside", "axis_ratio", "axis_along", "edge_share",
    "middle_share", "length_cover", "width_cover",
)

_ANGLE_BINS = 24
_LENGTH_BINS = 16


@numba.njit(cache=True, nogil=True)
def _kasa(xs, ys, use, n):  # pragma: no cover - compiled
    """Circle (cx, cy, r) fitted algebraically to the points with ``use`` set; r < 0 on failure."""
    sx = sy = sxx = syy = sxy = sz = sxz = syz = 0.0
    m = 0
    for i in range(n):
        if not use[i]:
            continue
        x, y = xs[i], ys[i]
        z = x * x + y * y
        sx += x
        sy += y
        sxx += x * x
        syy += y * y
        sxy += x * y
        sz += z
        sxz += x * z
        syz += y * z
        m += 1
    if m < 3:
        return 0.0, 0.0, -1.0
    # normal equations of min sum (z + D x + E y + F)^2
    a = np.array([[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, float(m)]])
    b = np.array([-sxz, -syz, -sz])
    det = np.linalg.det(a)
    if abs(det) < 1e-12 * max(1.0, abs(sxx * syy * m)):
        return 0.0, 0.0, -1.0
    d, e, f = np.linalg.solve(a, b)
    cx, cy = -d / 2, -e / 2
    r2 = cx * cx + cy * cy - f
    if r2 <= 0:
        return 0.0, 0.0, -1.0
    return cx, cy, np.sqrt(r2)


@numba.njit(cache=True, nogil=True)
def _shape_kernel(mask, x0s, y0s, ws, hs, out):  # pragma: no cover - compiled
    H, W = mask.shape
    nf = out.shape[1]
    for k in range(len(x0s)):
        xa, ya = max(x0s[k], 0), max(y0s[k], 0)
        xb, yb = min(x0s[k] + ws[k], W), min(y0s[k] + hs[k], H)
        for j in range(nf):
            out[k, j] = np.nan
        n = 0
        for y in range(ya, yb):
            for x in range(xa, xb):
                if mask[y, x]:
                    n += 1
        out[k, 0] = np.log1p(n)
        if n < 3:
            continue
        xs = np.empty(n)
        ys = np.empty(n)
        i = 0
        cx0 = x0s[k] + ws[k] / 2.0
        cy0 = y0s[k] + hs[k] / 2.0
        s = max(ws[k], hs[k]) / 2.0
        for y in range(ya, yb):
            for x in range(xa, xb):
                if mask[y, x]:
                    xs[i] = (x + 0.5 - cx0) / s
                    ys[i] = (y + 0.5 - cy0) / s
                    i += 1
        use = np.ones(n, np.bool_)
        cx, cy, r = _kasa(xs, ys, use, n)
        tol = 1.5 / s
        if r > 0:
            # one refit on the points near the first circle (a neighbour's pixels pull a fit away)
            band = max(3 * tol, 0.15 * r)
            for i in range(n):
                use[i] = abs(np.sqrt((xs[i] - cx) ** 2 + (ys[i] - cy) ** 2) - r) <= band
            c2 = _kasa(xs, ys, use, n)
            if c2[2] > 0:
                cx, cy, r = c2
        if r > 0 and r < 50:
            tol_r = max(tol, 0.06 * r)
            inl = 0
            ss = 0.0
            hit = np.zeros(_ANGLE_BINS, np.bool_)
            ixa, ixb, iya, iyb = 1e9, -1e9, 1e9, -1e9
            for i in range(n):
                d = np.sqrt((xs[i] - cx) ** 2 + (ys[i] - cy) ** 2) - r
                ss += d * d
                if abs(d) <= tol_r:
                    inl += 1
                    a = np.arctan2(ys[i] - cy, xs[i] - cx)
                    b = int((a + np.pi) / (2 * np.pi) * _ANGLE_BINS)
                    hit[min(max(b, 0), _ANGLE_BINS - 1)] = True
                    ixa, ixb = min(ixa, xs[i]), max(ixb, xs[i])
                    iya, iyb = min(iya, ys[i]), max(iyb, ys[i])
            covered = 0
            for b in range(_ANGLE_BINS):
                covered += hit[b]
            gap = 0
            run = 0
            for b in range(2 * _ANGLE_BINS):      # the longest run of empty bins, around the circle
                if hit[b % _ANGLE_BINS]:
                    run = 0
                else:
                    run += 1
                    gap = max(gap, min(run, _ANGLE_BINS))
            out[k, 1] = min(r, 10.0)
            out[k, 2] = max(min(cx, 10.0), -10.0)
            out[k, 3] = max(min(cy, 10.0), -10.0)
            out[k, 4] = inl / n
            out[k, 5] = min(np.sqrt(ss / n) / r, 10.0)
            out[k, 6] = covered / _ANGLE_BINS
            out[k, 7] = gap / _ANGLE_BINS
            if inl > 0:
                out[k, 8] = (ixb - ixa) * s / ws[k]
                out[k, 9] = (iyb - iya) * s / hs[k]
            # how far the whole circle reaches beyond the window (0: inside it)
            hx, hy = ws[k] / (2 * s), hs[k] / (2 * s)
            out[k, 10] = (max(0.0, cx + r - hx) + max(0.0, -hx - (cx - r)) + max(0.0, cy + r - hy)
                          + max(0.0, -hy - (cy - r))) / (2 * r)
        # principal axes
        mx = my = 0.0
        for i in range(n):
            mx += xs[i]
            my += ys[i]
        mx /= n
        my /= n
        cxx = cyy = cxy = 0.0
        for i in range(n):
            cxx += (xs[i] - mx) ** 2
            cyy += (ys[i] - my) ** 2
            cxy += (xs[i] - mx) * (ys[i] - my)
        tr, dt = cxx + cyy, cxx * cyy - cxy * cxy
        disc = np.sqrt(max(tr * tr / 4 - dt, 0.0))
        l1, l2 = tr / 2 + disc, max(tr / 2 - disc, 0.0)
        out[k, 11] = np.sqrt(l2 / l1) if l1 > 0 else 1.0
        wide = ws[k] >= hs[k]
        ang = 0.5 * np.arctan2(2 * cxy, cxx - cyy)     # the major axis against x
        out[k, 12] = abs(np.cos(ang)) if wide else abs(np.sin(ang))
        # the profile across the long side and the cover along it
        edge = mid = 0
        along = np.zeros(_LENGTH_BINS, np.bool_)
        across = np.zeros(_LENGTH_BINS, np.bool_)
        hx, hy = ws[k] / (2 * s), hs[k] / (2 * s)
        for i in range(n):
            if wide:
                t = (ys[i] + hy) / (2 * hy)
                u = (xs[i] + hx) / (2 * hx)
            else:
                t = (xs[i] + hx) / (2 * hx)
                u = (ys[i] + hy) / (2 * hy)
            if t < 0.2 or t > 0.8:
                edge += 1
            elif 0.35 <= t <= 0.65:
                mid += 1
            along[min(max(int(u * _LENGTH_BINS), 0), _LENGTH_BINS - 1)] = True
            across[min(max(int(t * _LENGTH_BINS), 0), _LENGTH_BINS - 1)] = True
        out[k, 13] = edge / n
        out[k, 14] = mid / n
        ca = cb = 0
        for b in range(_LENGTH_BINS):
            ca += along[b]
            cb += across[b]
        out[k, 15] = ca / _LENGTH_BINS
        out[k, 16] = cb / _LENGTH_BINS


def shape_features(mask: np.ndarray, windows: np.ndarray, *, offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """The shape features of each window (columns :data:`SHAPE_FEATURES`; NaN where a fit failed).

    Parameters
    ----------
    mask : (h, w) array
        Occupied pixels (non-zero) of a slice, or of a crop of it starting at ``offset``.
    windows : (n, 4)
        MOT boxes in the slice.
    offset : (x, y)

    Returns
    -------
    (n, len(SHAPE_FEATURES)) float64
    """
    w = np.asarray(windows, float).reshape(-1, 4)
    m = np.ascontiguousarray(np.asarray(mask) > 0)
    x0 = np.round(w[:, 0] - 1 - offset[0]).astype(np.int64)
    y0 = np.round(w[:, 1] - 1 - offset[1]).astype(np.int64)
    ww = np.maximum(np.round(w[:, 2]).astype(np.int64), 1)
    hh = np.maximum(np.round(w[:, 3]).astype(np.int64), 1)
    out = np.empty((len(w), len(SHAPE_FEATURES)), np.float64)
    _shape_kernel(m, x0, y0, ww, hh, out)
    return out


@numba.njit(cache=True, nogil=True)
def _extend_kernel(mask, boxes, min_inliers, out, changed):  # pragma: no cover - compiled
    H, W = mask.shape
    for k in range(boxes.shape[0]):
        x0, y0 = int(boxes[k, 0]), int(boxes[k, 1])
        x1, y1 = x0 + int(boxes[k, 2]), y0 + int(boxes[k, 3])
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3]
        changed[k] = False
        xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
        n = 0
        for y in range(ya, yb):
            for x in range(xa, xb):
                if mask[y, x]:
                    n += 1
        if n < 8:
            continue
        xs = np.empty(n)
        ys = np.empty(n)
        i = 0
        for y in range(ya, yb):
            for x in range(xa, xb):
                if mask[y, x]:
                    xs[i] = x + 0.5
                    ys[i] = y + 0.5
                    i += 1
        use = np.ones(n, np.bool_)
        cx, cy, r = _kasa(xs, ys, use, n)
        if r <= 0:
            continue
        for _ in range(2):
            band = max(4.5, 0.15 * r)
            for i in range(n):
                use[i] = abs(np.sqrt((xs[i] - cx) ** 2 + (ys[i] - cy) ** 2) - r) <= band
            c2 = _kasa(xs, ys, use, n)
            if c2[2] <= 0:
                break
            cx, cy, r = c2
        side = max(x1 - x0, y1 - y0)
        if r < 2 or r > 2.0 * side:
            continue
        tol = max(1.5, 0.04 * r)
        inl = 0
        for i in range(n):
            if abs(np.sqrt((xs[i] - cx) ** 2 + (ys[i] - cy) ** 2) - r) <= tol:
                inl += 1
        if inl < min_inliers * n:
            continue
        # the occupied pixels on that circle anywhere around it: the whole ring's extent
        ex0, ey0, ex1, ey1 = xa, ya, xb - 1, yb - 1
        lo_x, hi_x = max(int(cx - r - tol) - 1, 0), min(int(cx + r + tol) + 2, W)
        lo_y, hi_y = max(int(cy - r - tol) - 1, 0), min(int(cy + r + tol) + 2, H)
        for y in range(lo_y, hi_y):
            for x in range(lo_x, hi_x):
                if mask[y, x] and abs(np.sqrt((x + 0.5 - cx) ** 2 + (y + 0.5 - cy) ** 2) - r) <= tol:
                    ex0, ex1 = min(ex0, x), max(ex1, x)
                    ey0, ey1 = min(ey0, y), max(ey1, y)
        if ex0 < xa or ey0 < ya or ex1 > xb - 1 or ey1 > yb - 1:
            out[k, 0], out[k, 1] = ex0, ey0
            out[k, 2], out[k, 3] = ex1 - ex0 + 1, ey1 - ey0 + 1
            changed[k] = True


def extend_arcs(mask: np.ndarray, boxes: np.ndarray, *, min_inliers: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Grow each box that holds a circle arc to every occupied pixel on that circle around it.

    A ground-truth box is the extent of all its cylinder's points in the slice, the sparse far side
    of a large vessel included; a window on the dense arc alone misses that box by IoU. A box whose
    pixels fit one circle (``min_inliers`` of them within max(1.5 px, 4 % of the radius)) is grown
    to the extent of the occupied pixels anywhere on that circle.

    Parameters
    ----------
    mask : (h, w) array
        Occupied pixels of the slice.
    boxes : (n, 4)
        MOT boxes.

    Returns
    -------
    boxes : (n, 4) float64
        MOT boxes, grown where an arc went on.
    changed : (n,) bool
    """
    b = np.asarray(boxes, float).reshape(-1, 4).copy()
    b[:, 0] -= 1
    b[:, 1] -= 1
    out = np.empty_like(b)
    changed = np.zeros(len(b), np.bool_)
    _extend_kernel(np.ascontiguousarray(np.asarray(mask) > 0), np.round(b), float(min_inliers), out, changed)
    out[:, 0] += 1
    out[:, 1] += 1
    return out, changed
