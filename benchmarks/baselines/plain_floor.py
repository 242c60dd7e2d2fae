"""The plain floor: circle-fit each blob of each slice, link similar circles across frames.

DESIGN.md section 5 quotes this floor (recall 0.47-0.50 with z slices only, 0.75-0.86 with x, y
and z slices, precision 0.56-0.90, about 1 s per 0.7 M points) so that the benchmark scenes can be
checked for being hard enough: a scene on which the floor scores far above those figures is too
easy. It is deliberately a floor, not a competitor, and its defaults (:class:`PlainFloorParams`)
were chosen once from the method's geometry and the scanner, not tuned on a benchmark scene.

Per slicing axis ``d`` (with the contract's image axes ``u``, ``v``, DESIGN.md section 3):

1. **Slices**: frame ``i = 1..L`` holds the points with ``|c - c_i| <= half_width``, ``c_i = c_min +
   i * interval`` (the contract's slicing; plain numpy binning, not the numba slicer).
2. **Blobs**: in each frame, the pixels (``pixel`` m) holding a point, dilated by ``dilate``
   pixels (scan lines a few cm apart stay one blob), are labelled into 8-connected components
   (:func:`scipy.ndimage.label`); a point takes its pixel's component.
3. **Circles**: each blob of at least ``min_points`` points whose extent fits a circle of
   ``max_radius`` is fitted by :func:`slicetrack.geometry.cylinder_fit.circle_fit_2d` (Kasa, then
   geometric refinement). A circle is kept when ``min_radius <= r <= max_radius``, its rms residual
   is at most ``max_rms_rel * r + max_rms_abs`` and its points cover at least ``min_arc_deg`` of
   the circumference (16 angular sectors; a scanner sees at most half a pipe from one station, and
   its grazing ends thinly).
4. **Links**: a circle of frame ``f`` continues the chain whose last circle is in frame ``f - 1``
   (or up to ``max_skip`` frames earlier) when their centres are within ``max(r, link_dist_abs)``
   and their radii within ``link_radius_rel`` of the larger; greedy one-to-one, closest first.
5. **Cylinders**: every chain of at least ``min_circles`` circles becomes a cylinder: the axis is
   the line fitted (SVD) through the circles' 3D centres, the radius their mean radius, the ends
   where that line crosses the first and last frame planes, pushed out by half an interval (the
   band a frame stands for).

With several axes the detections are pooled, and of two that match each other by the contract's
rule (:func:`slicetrack.geometry.cylinders.admissible_matrix`, either way round) the one with
more points is kept.

Everything is vectorised numpy except the loops over frames and over candidate blobs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from slicetrack.geometry.cylinder_fit import circle_fit_2d
from slicetrack.geometry.cylinders import Cylinder, admissible_matrix
from slicetrack.slicing.params import axis_basis, parse_axis

__all__ = ["PlainFloorParams", "plain_floor", "detect_along_axis", "merge_duplicates"]

_SECTORS = 16
_EIGHT = np.ones((3, 3), bool)


@dataclass(frozen=True)
class PlainFloorParams:
    """Defaults of the plain floor (documented, not tuned on a benchmark scene).

    Attributes
    ----------
    interval, half_width : float
        Slicing, m: the paper's 7.1 defaults (0.1, 0.035).
    pixel : float
        Occupancy grid cell of the blob search, m (0.02).
    dilate : int
        Pixels the occupancy is dilated by before labelling (1: points up to ~2 pixels apart, e.g.
        neighbouring scan lines of a far surface, join one blob).
    min_points : int
        Smallest blob fitted (8).
    min_radius, max_radius : float
        Circles kept, m (0.01 .. 1.5).
    max_rms_rel, max_rms_abs : float
        Largest rms residual of a kept circle: ``max_rms_rel * r + max_rms_abs`` (0.05, 0.002 m).
    min_arc_deg : float
        Smallest angular coverage of a kept circle, degrees (90, a quarter circle; counted in
        22.5-degree sectors, so a sparse scanned half-pipe whose grazing ends hold few points still
        passes).
    link_dist_abs : float
        Centres of linked circles within ``max(r, link_dist_abs)``, m (0.03).
    link_radius_rel : float
        Radii of linked circles within this fraction of the larger (0.2).
    max_skip : int
        Frames without a circle a chain may jump (1).
    min_circles : int
        Circles a chain needs to become a cylinder (3).
    """

    interval: float = 0.1
    half_width: float = 0.035
    pixel: float = 0.02
    dilate: int = 1
    min_points: int = 8
    min_radius: float = 0.01
    max_radius: float = 1.5
    max_rms_rel: float = 0.05
    max_rms_abs: float = 0.002
    min_arc_deg: float = 90.0
    link_dist_abs: float = 0.03
    link_radius_rel: float = 0.2
    max_skip: int = 1
    min_circles: int = 3

    def __post_init__(self) -> None:
        for name in ("interval", "half_width", "pixel", "min_radius", "max_radius", "link_dist_abs"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"plain floor {name} {v!r}: must be a positive number")
        if self.half_width >= self.interval / 2:
            raise ValueError(f"plain floor half_width {self.half_width} must be below interval/2")
        if self.min_radius >= self.max_radius:
            raise ValueError("plain floor min_radius must be below max_radius")
        if self.min_points < 3 or self.min_circles < 2 or self.max_skip < 0 or self.dilate < 0:
            raise ValueError("plain floor min_points >= 3, min_circles >= 2, max_skip >= 0, dilate >= 0")


def _as_points(cloud: Any) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float64 work coordinates and the origin to add back (PointCloud or absolute array)."""
    if hasattr(cloud, "xyz") and hasattr(cloud, "origin"):
        return np.asarray(cloud.xyz, dtype=np.float64), np.asarray(cloud.origin, dtype=np.float64)
    pts = np.asarray(cloud, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points of shape {pts.shape}: expected (N, 3)")
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return pts, np.zeros(3)
    origin = np.floor(pts.min(axis=0))
    return pts - origin, origin


# ---------------------------------------------------------------------- stages
def _frames(pts: np.ndarray, d: np.ndarray, p: PlainFloorParams) -> tuple[np.ndarray, np.ndarray, float, int]:
    """In-frame points (indices, 1-based frames) of the contract's slicing along ``d``."""
    c = pts @ d
    c_min = float(c.min())
    n_frames = int(math.floor((float(c.max()) - c_min) / p.interval))
    k = np.rint((c - c_min) / p.interval).astype(np.int64)
    keep = (k >= 1) & (k <= n_frames) & (np.abs(c - (c_min + k * p.interval)) <= p.half_width)
    idx = np.flatnonzero(keep)
    return idx, k[idx], c_min, n_frames


def _blobs(a: np.ndarray, b: np.ndarray, frame: np.ndarray, p: PlainFloorParams) -> np.ndarray:
    """Global blob id (>= 0) of every in-frame point; points sorted by frame on input."""
    blob = np.empty(len(a), np.int64)
    bounds = np.flatnonzero(np.diff(frame)) + 1
    starts = np.concatenate([[0], bounds])
    stops = np.concatenate([bounds, [len(a)]])
    next_id = 0
    for s, e in zip(starts, stops):
        fa, fb = a[s:e], b[s:e]
        col = ((fa - fa.min()) / p.pixel).astype(np.int64) + p.dilate
        row = ((fb - fb.min()) / p.pixel).astype(np.int64) + p.dilate
        grid = np.zeros((int(row.max()) + 1 + p.dilate, int(col.max()) + 1 + p.dilate), bool)
        grid[row, col] = True
        for _ in range(p.dilate):                      # 3x3 dilation, separable
            g = grid.copy()
            g[1:] |= grid[:-1]
            g[:-1] |= grid[1:]
            grid = g.copy()
            grid[:, 1:] |= g[:, :-1]
            grid[:, :-1] |= g[:, 1:]
        lab, n = ndimage.label(grid, _EIGHT)
        blob[s:e] = lab[row, col] - 1 + next_id
        next_id += n
    return blob


def _kasa_screen(a: np.ndarray, b: np.ndarray, starts: np.ndarray, counts: np.ndarray, cand: np.ndarray,
                 p: PlainFloorParams) -> np.ndarray:
    """Which candidate blobs are worth :func:`circle_fit_2d` (its refinement costs ~1 ms a blob).

    A vectorised algebraic (Kasa) circle fit of every candidate at once, on blob-centred points;
    blobs whose Kasa circle is out of the radius range (with a factor 2 of slack: Kasa shrinks
    partial arcs) or whose rms geometric residual is over three times the kept threshold are
    dropped. The screen is loose: what it keeps is judged by the real fit.
    """
    if not len(cand):
        return np.zeros(0, bool)
    seg = np.repeat(np.arange(len(cand)), counts[cand])
    take = np.concatenate([np.arange(starts[j], starts[j] + counts[j]) for j in cand])
    x, y = a[take], b[take]
    n = counts[cand].astype(np.float64)
    x = x - (np.bincount(seg, x) / n)[seg]
    y = y - (np.bincount(seg, y) / n)[seg]
    z = x * x + y * y
    sxx, syy, sxy = np.bincount(seg, x * x), np.bincount(seg, y * y), np.bincount(seg, x * y)
    sxz, syz, sz = np.bincount(seg, x * z), np.bincount(seg, y * z), np.bincount(seg, z)
    det = sxx * syy - sxy * sxy
    good = np.abs(det) > 1e-12 * np.maximum(sxx * syy, 1e-300)
    det = np.where(good, det, 1.0)
    cx = 0.5 * (syy * sxz - sxy * syz) / det
    cy = 0.5 * (sxx * syz - sxy * sxz) / det
    r2 = sz / n + cx * cx + cy * cy
    r = np.sqrt(np.clip(r2, 0.0, None))
    res = np.hypot(x - cx[seg], y - cy[seg]) - r[seg]
    rms = np.sqrt(np.bincount(seg, res * res) / n)
    return (good & (r >= 0.5 * p.min_radius) & (r <= 2.0 * p.max_radius)
            & (rms <= 3.0 * (p.max_rms_rel * r + p.max_rms_abs)))


def _circles(a: np.ndarray, b: np.ndarray, blob: np.ndarray, p: PlainFloorParams) -> np.ndarray:
    """Kept circles as rows ``(blob, cx, cy, r, rms, n)``."""
    order = np.argsort(blob, kind="stable")
    sb, sa, sbb = blob[order], a[order], b[order]
    starts = np.flatnonzero(np.r_[True, sb[1:] != sb[:-1]])
    counts = np.diff(np.r_[starts, len(sb)])
    ext_a = np.maximum.reduceat(sa, starts) - np.minimum.reduceat(sa, starts)
    ext_b = np.maximum.reduceat(sbb, starts) - np.minimum.reduceat(sbb, starts)
    extent = np.maximum(ext_a, ext_b)
    cand = np.flatnonzero((counts >= p.min_points) & (extent <= 2.0 * p.max_radius + 2 * p.pixel)
                          & (extent >= p.min_radius))
    cand = cand[_kasa_screen(sa, sbb, starts, counts, cand, p)]
    need = int(math.ceil(p.min_arc_deg / (360.0 / _SECTORS) - 1e-9))
    rows = []
    for j in cand:
        s, n = starts[j], counts[j]
        xy = np.column_stack([sa[s:s + n], sbb[s:s + n]])
        cx, cy, r, rms = circle_fit_2d(xy)
        if not (math.isfinite(r) and p.min_radius <= r <= p.max_radius):
            continue
        if rms > p.max_rms_rel * r + p.max_rms_abs:
            continue
        ang = np.arctan2(xy[:, 1] - cy, xy[:, 0] - cx)
        sectors = np.unique(((ang + math.pi) / (2 * math.pi) * _SECTORS).astype(np.int64) % _SECTORS)
        if len(sectors) < need:
            continue
        rows.append((sb[s], cx, cy, r, rms, n))
    return np.array(rows, dtype=np.float64).reshape(-1, 6)


def _link(frame: np.ndarray, cx: np.ndarray, cy: np.ndarray, r: np.ndarray, p: PlainFloorParams) -> list[list[int]]:
    """Chains of circle indices (circles sorted by frame), greedy closest-first per frame."""
    chains: list[list[int]] = []
    open_chains: list[int] = []            # indices into chains whose last circle may still continue
    frames = np.unique(frame)
    by_frame = {int(f): np.flatnonzero(frame == f) for f in frames}
    for f in frames:
        f = int(f)
        here = by_frame[f]
        # chains still open: last circle within max_skip + 1 frames
        open_chains = [c for c in open_chains if f - int(frame[chains[c][-1]]) <= p.max_skip + 1]
        taken_c: set[int] = set()
        taken_h: set[int] = set()
        if open_chains:
            last = np.array([chains[c][-1] for c in open_chains])
            dist = np.hypot(cx[last][:, None] - cx[here][None, :], cy[last][:, None] - cy[here][None, :])
            rl, rh = r[last][:, None], r[here][None, :]
            ok = ((dist <= np.maximum(np.maximum(rl, rh), p.link_dist_abs))
                  & (np.abs(rl - rh) <= p.link_radius_rel * np.maximum(rl, rh)))
            # prefer the most recent frame, then the closest centre
            gap = (f - frame[last])[:, None].astype(np.float64)
            key = np.where(ok, gap * 1e6 + dist, np.inf)
            for flat in np.argsort(key, axis=None):
                i, j = divmod(int(flat), len(here))
                if not np.isfinite(key[i, j]):
                    break
                if i in taken_c or j in taken_h:
                    continue
                taken_c.add(i)
                taken_h.add(j)
                chains[open_chains[i]].append(int(here[j]))
        for j, h in enumerate(here):
            if j not in taken_h:
                chains.append([int(h)])
                open_chains.append(len(chains) - 1)
    return chains


def detect_along_axis(cloud: Any, axis: Any = "z", *, params: PlainFloorParams | None = None,
                      first_id: int = 1, stats: dict | None = None) -> list[Cylinder]:
    """The plain floor along one slicing axis.

    Parameters
    ----------
    cloud : PointCloud or (N, 3) array_like
        A PointCloud (``xyz`` relative to ``origin``) or absolute coordinates.
    axis : {"x", "y", "z"} or 3-vector
    params : PlainFloorParams, optional
    first_id : int
        Id of the first cylinder returned.
    stats : dict, optional
        Filled with counts per stage (``frames``, ``in_frame``, ``blobs``, ``circles``, ``chains``).

    Returns
    -------
    list of Cylinder
        In the input's coordinates; ``orientation`` "invariant" (a chain of circles runs along
        the slicing axis), ``n_points`` the points of its blobs, ``score`` its number of circles.
    """
    p = params or PlainFloorParams()
    pts, origin = _as_points(cloud)
    return _detect(pts, origin, axis, p, first_id, stats)


def _detect(pts: np.ndarray, origin: np.ndarray, axis: Any, p: PlainFloorParams, first_id: int,
            stats: dict | None) -> list[Cylinder]:
    u, v, d = axis_basis(np.asarray(parse_axis(axis)))
    out: list[Cylinder] = []
    if len(pts) < p.min_points:
        return out
    idx, frame, c_min, n_frames = _frames(pts, d, p)
    if stats is not None:
        stats.update(frames=n_frames, in_frame=int(len(idx)))
    if not len(idx):
        return out
    order = np.argsort(frame, kind="stable")
    idx, frame = idx[order], frame[order]
    q = pts[idx]
    a, b = q @ u, q @ v
    blob = _blobs(a, b, frame, p)
    circ = _circles(a, b, blob, p)
    blob_frame = np.zeros(int(blob.max()) + 1, np.int64)
    blob_frame[blob] = frame
    cframe = blob_frame[circ[:, 0].astype(np.int64)]
    chains = _link(cframe, circ[:, 1], circ[:, 2], circ[:, 3], p)
    if stats is not None:
        stats.update(blobs=int(blob.max()) + 1, circles=int(len(circ)),
                     chains=sum(len(ch) >= p.min_circles for ch in chains))
    for ch in chains:
        if len(ch) < p.min_circles:
            continue
        ch = np.asarray(ch)
        cf = cframe[ch].astype(np.float64)
        cc = c_min + cf * p.interval
        centres = circ[ch, 1:2] * u + circ[ch, 2:3] * v + cc[:, None] * d       # (k, 3)
        mean = centres.mean(axis=0)
        w = np.linalg.svd(centres - mean, full_matrices=False)[2][0]
        if w @ d < 0:
            w = -w
        wd = float(w @ d)
        if wd < 1e-3:
            continue
        # where the line crosses the planes c = c_first - interval/2 and c = c_last + interval/2
        c0, c1 = cc.min() - p.interval / 2, cc.max() + p.interval / 2
        mc = float(mean @ d)
        p0 = mean + w * (c0 - mc) / wd + origin
        p1 = mean + w * (c1 - mc) / wd + origin
        out.append(Cylinder(first_id + len(out), p0, p1, float(circ[ch, 3].mean()), orientation="invariant",
                            n_points=int(circ[ch, 5].sum()), score=float(len(ch))))
    return out


def merge_duplicates(cylinders: Sequence[Cylinder]) -> list[Cylinder]:
    """Of cylinders matching each other (the contract's rule, either way round), keep the one with
    the most points (then the most circles); the survivors are renumbered 1..n."""
    cyl = list(cylinders)
    if not cyl:
        return []
    same = admissible_matrix(cyl, cyl)
    same = same | same.T
    order = sorted(range(len(cyl)), key=lambda i: (-cyl[i].n_points, -cyl[i].score, i))
    kept: list[int] = []
    for i in order:
        if not any(same[i, k] for k in kept):
            kept.append(i)
    return [Cylinder(n + 1, cyl[i].p0, cyl[i].p1, cyl[i].radius, cyl[i].orientation, cyl[i].n_points,
                     cyl[i].score) for n, i in enumerate(kept)]


def plain_floor(cloud: Any, *, axes: Sequence[Any] | str = ("z",), params: PlainFloorParams | None = None,
                stats: dict | None = None) -> list[Cylinder]:
    """Run the plain floor along each of ``axes`` and merge duplicates across them.

    Parameters
    ----------
    cloud : PointCloud or (N, 3) array_like
        A PointCloud (``xyz`` relative to ``origin``) or absolute coordinates.
    axes : sequence of {"x", "y", "z"} or 3-vectors, or a string such as ``"xyz"``
    params : PlainFloorParams, optional
    stats : dict, optional
        Filled with per-axis stage counts (``stats[axis_name]``) and ``merged``.

    Returns
    -------
    list of Cylinder
        Ids 1..n, in the input's coordinates.
    """
    p = params or PlainFloorParams()
    if isinstance(axes, str):
        axes = list(axes) if all(ch in "xyz" for ch in axes) else [axes]
    pts, origin = _as_points(cloud)
    found: list[Cylinder] = []
    for ax in axes:
        st: dict = {}
        found += _detect(pts, origin, ax, p, len(found) + 1, st)
        if stats is not None:
            stats[str(ax)] = st
    merged = merge_duplicates(found) if len(axes) > 1 else found
    if stats is not None:
        stats["merged"] = len(merged)
    return merged
