"""Circle arcs in a slice: growing a proposal on an arc to the whole ring.

A ground-truth box is the extent of all its cylinder's points in the slice. A large vessel scanned
from one side leaves a dense arc facing the scanner and a sparse one behind, and the cascade's best
window is the dense arc alone, which misses the box by IoU. :func:`extend_arcs` fits a circle to a
box's occupied pixels (the algebraic fit of Kasa, refitted twice on the pixels near it) and, when
the pixels lie on it, grows the box to every occupied pixel on that circle.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["extend_arcs", "ARC_MIN_BANDS"]

#: a box holds an arc only if its short side spans this many inlier bands (2.5: arcs of >= 52 degrees;
#: the sagitta of an arc of angle a is r (1 - cos(a/2)), the band 0.04 r)
ARC_MIN_BANDS = 2.5


@numba.njit(cache=True, nogil=True)
def _kasa(xs, ys, use, n):  # pragma: no cover - compiled
    """Circle (cx, cy, r) fitted algebraically to the points with ``use`` set; r < 0 on failure.

    The Kasa fit of :func:`slicetrack.geometry.cylinder_fit.circle_fit_2d` without its refinement,
    compiled, for the loop of :func:`extend_arcs` (tested equal to it).
    """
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
        # a box no thicker than a few inlier bands shows no curvature: a long strip fits any circle
        # large enough, and growing it along that circle would take in whatever lies beside it
        if min(x1 - x0, y1 - y0) < ARC_MIN_BANDS * tol:
            continue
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
    to the extent of the occupied pixels anywhere on that circle. A box thinner than
    :data:`ARC_MIN_BANDS` inlier bands stays: its pixels show no curvature (a long strip fits any
    circle large enough).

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
