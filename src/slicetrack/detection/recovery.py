"""3D recovery: a track's boxes back to the cloud's points, a robust cylinder fit, per-point labels.

Each box of a track selects, through ``points.npz``, the points of its frame whose pixel lies in
the box (the mapping of ``slices.json``). The fit (:func:`slicetrack.geometry.cylinder_fit.fit_cylinder`,
soft-L1 least squares) starts, for an invariant track, from the line through the box centres in 3D
and half the boxes' smaller side as the radius; for a variant track (a strip in the slice plane),
from the strip's long direction in the slice plane and the largest width the strip reaches over its
frames (the chord of a pipe cut near its axis is its diameter). The ends are the inliers' extent
along the axis. A degenerate fit is a returned failure with its reason, never an exception.

Fragments of one cylinder (a track that ended and a new one that began on the same pipe) are
fused: two cylinders with axes within 5 degrees, radii within the matching tolerance, each axis
within reach of the other's end points and a gap along the axis of at most ``max_gap`` are fitted
again as one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from slicetrack.detection.mdp import Track
from slicetrack.errors import ParameterError
from slicetrack.geometry.cylinder_fit import CylinderFit, CylinderFitParams, fit_cylinder
from slicetrack.geometry.cylinders import Cylinder
from slicetrack.slicing.mapping import SliceMapping

__all__ = ["RecoveryParams", "Recovered", "RecoveryResult", "track_points", "recover_track", "recover_tracks"]


@dataclass(frozen=True)
class RecoveryParams:
    """Options of the 3D recovery.

    Parameters
    ----------
    margin : int
        Pixels added around each box when gathering its points.
    min_points : int
        Tracks with fewer points are not fitted.
    max_radius : float
        Fits with a larger radius are failures, m.
    min_length_over_radius : float
        A fitted cylinder shorter than this many radii is a failure (a sphere's cap, a blob).
    max_rms_fraction : float
        A fit whose inlier RMS exceeds this fraction of its radius (plus 5 mm) is a failure.
    fuse : bool
        Fuse fragments of one cylinder.
    max_gap : float
        Largest gap along the axis between two fragments that are fused, m.
    fit : CylinderFitParams
    """

    margin: int = 1
    min_points: int = 30
    max_radius: float = 3.0
    min_length_over_radius: float = 0.5
    max_rms_fraction: float = 0.25
    fuse: bool = True
    max_gap: float = 0.5
    fit: CylinderFitParams = field(default_factory=CylinderFitParams)

    def __post_init__(self) -> None:
        if self.margin < 0 or self.min_points < 3 or not self.max_radius > 0 or self.max_gap < 0:
            raise ParameterError("margin >= 0, min_points >= 3, max_radius > 0 and max_gap >= 0 are required")


@dataclass(frozen=True, eq=False)
class Recovered:
    """The outcome for one track (or a fused group of tracks).

    Attributes
    ----------
    tracks : tuple of int
        The track ids behind it.
    fit : CylinderFit
    points : (n,) int64
        Indices into the cloud of the points gathered from the boxes.
    reason : str
        Why there is no cylinder ("" when there is one).
    """

    tracks: tuple[int, ...]
    fit: CylinderFit | None
    points: np.ndarray
    reason: str = ""
    orientation: str = ""
    score: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.reason


@dataclass(frozen=True, eq=False)
class RecoveryResult:
    """Cylinders of a sequence and the cloud's per-point labels.

    Attributes
    ----------
    cylinders : list of Cylinder
        In the cloud's own (input) coordinates; ids 1..n.
    cylinder_of_track : dict of int to int
        Track id -> cylinder id.
    labels : (N,) int32
        Per cloud point: the id of the cylinder whose inlier it is, 0 for none.
    failures : list of Recovered
        Tracks without a cylinder, with their reasons.
    """

    cylinders: list[Cylinder]
    cylinder_of_track: dict[int, int]
    labels: np.ndarray
    failures: list[Recovered]


class _FramePoints:
    """Per frame, the indices and pixel coordinates of its points (computed once per frame)."""

    def __init__(self, xyz: np.ndarray, mapping: SliceMapping, offsets: np.ndarray, indices: np.ndarray) -> None:
        self.xyz, self.mapping, self.offsets, self.indices = xyz, mapping, offsets, indices
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def get(self, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hit = self._cache.get(frame)
        if hit is None:
            idx = np.asarray(self.indices[self.offsets[frame - 1]:self.offsets[frame]], dtype=np.int64)
            m = self.mapping
            p = np.asarray(self.xyz[idx], dtype=np.float64)    # relative to the cloud's origin, as slicing saw them
            col = np.floor((p @ m.u - m.a_min) / m.pixel).astype(np.int64)
            row = np.floor((m.b_max - p @ m.v) / m.pixel).astype(np.int64)
            hit = (idx, col, row)
            if len(self._cache) > 8:
                self._cache.pop(next(iter(self._cache)))
            self._cache[frame] = hit
        return hit


def track_points(track: Track, frame_points: _FramePoints, *, margin: int = 1) -> np.ndarray:
    """Indices of the cloud's points inside a track's boxes (each in its own frame)."""
    out = []
    for f, (left, top, w, h) in zip(track.frames.tolist(), track.boxes):
        idx, col, row = frame_points.get(int(f))
        c0, r0 = left - 1 - margin, top - 1 - margin
        inside = (col >= c0) & (col < left - 1 + w + margin) & (row >= r0) & (row < top - 1 + h + margin)
        out.append(idx[inside])
    return np.unique(np.concatenate(out)) if out else np.zeros(0, np.int64)


def _box_centres_3d(track: Track, mapping: SliceMapping) -> np.ndarray:
    """(n, 3) centres of the boxes on their slice planes, relative to the origin."""
    b = track.boxes
    col = b[:, 0] - 1 + b[:, 2] / 2
    row = b[:, 1] - 1 + b[:, 3] / 2
    return mapping.pixel_to_world(col, row, track.frames.astype(float)) - mapping.origin


def _initial(track: Track, pts: np.ndarray, mapping: SliceMapping) -> tuple[np.ndarray | None, np.ndarray, float]:
    """(axis, centre, radius) to start the fit from."""
    px = mapping.pixel
    if not track.variant:
        centres = _box_centres_3d(track, mapping)
        radius = float(np.median(np.minimum(track.boxes[:, 2], track.boxes[:, 3]))) * px / 2
        if len(centres) >= 2:
            c = centres.mean(axis=0)
            _, _, vt = np.linalg.svd(centres - c, full_matrices=False)
            axis = vt[0]
            if abs(axis @ mapping.axis) < 0.2:     # centres too close for a direction: take the slicing axis
                axis = mapping.axis
            return axis, c, radius
        return mapping.axis.copy(), centres[0], radius
    # a strip: the long side of the boxes lies along the axis, in the slice plane
    b = track.boxes
    wide = np.median(b[:, 2]) >= np.median(b[:, 3])
    axis = mapping.u.copy() if wide else mapping.v.copy()
    # refine the in-plane direction by the points' own principal direction in the plane
    q = pts - pts.mean(axis=0)
    a, bb = q @ mapping.u, q @ mapping.v
    cov = np.cov(np.stack([a, bb])) if len(q) > 2 else np.eye(2)
    w, v = np.linalg.eigh(cov)
    d2 = v[:, -1]
    axis = d2[0] * mapping.u + d2[1] * mapping.v
    across = np.minimum(b[:, 2], b[:, 3]) * px
    radius = float(across.max()) / 2
    return axis, pts.mean(axis=0), max(radius, px)


def recover_track(track: Track, frame_points: _FramePoints, *, params: RecoveryParams | None = None) -> Recovered:
    """Gather a track's points and fit its cylinder (a failure is returned with its reason)."""
    rp = params or RecoveryParams()
    idx = track_points(track, frame_points, margin=rp.margin)
    return _fit(idx, [track], frame_points, rp)


def _fit(idx: np.ndarray, tracks: list[Track], frame_points: _FramePoints, rp: RecoveryParams) -> Recovered:
    ids = tuple(t.id for t in tracks)
    main = max(tracks, key=lambda t: len(t.frames))
    orientation = main.orientation
    score = float(np.mean(np.concatenate([t.scores for t in tracks])))
    if len(idx) < rp.min_points:
        return Recovered(ids, None, idx, f"{len(idx)} points in its boxes (fewer than {rp.min_points})",
                         orientation, score)
    pts = np.asarray(frame_points.xyz[idx], dtype=np.float64)
    mapping = frame_points.mapping
    if len(tracks) == 1:
        axis, centre, radius = _initial(main, pts, mapping)
    else:
        axis, centre, radius = None, None, None
    fit = fit_cylinder(pts, axis=axis, centre=centre, radius=radius, params=rp.fit)
    if not fit.ok and axis is not None:        # a bad start: the fit's own initial guess
        fit = fit_cylinder(pts, params=rp.fit)
    if not fit.ok:
        return Recovered(ids, fit, idx, f"fit failed: {fit.reason}", orientation, score)
    if fit.radius > rp.max_radius:
        return Recovered(ids, fit, idx, f"radius {fit.radius:.3f} m above {rp.max_radius} m", orientation, score)
    if fit.length < rp.min_length_over_radius * fit.radius:
        return Recovered(ids, fit, idx, f"length {fit.length:.3f} m under {rp.min_length_over_radius} radii",
                         orientation, score)
    if fit.rms > rp.max_rms_fraction * fit.radius + 0.005:
        return Recovered(ids, fit, idx, f"rms {fit.rms:.4f} m: not a cylinder", orientation, score)
    return Recovered(ids, fit, idx, "", orientation, score)


def _fusable(a: CylinderFit, b: CylinderFit, max_gap: float) -> bool:
    ax, bx = a.axis, b.axis
    if abs(float(ax @ bx)) < np.cos(np.radians(5.0)):
        return False
    r = max(a.radius, b.radius)
    if abs(a.radius - b.radius) > max(0.15 * r, 0.01):
        return False
    reach = max(r / 2, 0.03)

    def dist_to_line(p, q0, d):
        v = p - q0
        return float(np.linalg.norm(v - (v @ d) * d))

    if max(dist_to_line(b.p0, a.p0, ax), dist_to_line(b.p1, a.p0, ax)) > reach:
        return False
    if max(dist_to_line(a.p0, b.p0, bx), dist_to_line(a.p1, b.p0, bx)) > reach:
        return False
    ta = sorted([0.0, float((a.p1 - a.p0) @ ax)])
    tb = sorted([float((b.p0 - a.p0) @ ax), float((b.p1 - a.p0) @ ax)])
    gap = max(tb[0] - ta[1], ta[0] - tb[1])
    return gap <= max_gap


def recover_tracks(tracks: list[Track], xyz: np.ndarray, origin: np.ndarray, mapping: SliceMapping,
                   offsets: np.ndarray, indices: np.ndarray, *, params: RecoveryParams | None = None,
                   progress: Callable[[str, int, int], None] | None = None) -> RecoveryResult:
    """Cylinders of every track of a sequence.

    Parameters
    ----------
    tracks : list of Track
    xyz : (N, 3) float32 or float64
        The cloud as loaded (relative to ``origin``; the indices of ``points.npz`` point into it).
    origin : (3,) float64
        Added back to every output coordinate.
    mapping : SliceMapping
    offsets, indices : arrays of ``points.npz``
    params : RecoveryParams, optional
    progress : callable, optional
        ``progress("recovery", done, total)``.

    Returns
    -------
    RecoveryResult
    """
    rp = params or RecoveryParams()
    fp = _FramePoints(xyz, mapping, offsets, indices)
    # frame order keeps the per-frame cache warm
    order = sorted(range(len(tracks)), key=lambda i: int(tracks[i].frames[0]))
    done: list[Recovered] = []
    for k, i in enumerate(order):
        done.append(recover_track(tracks[i], fp, params=rp))
        if progress is not None:
            progress("recovery", k + 1, len(order) + (1 if rp.fuse else 0))
    by_id = {t.id: t for t in tracks}
    good = [r for r in done if r.ok]
    failures = [r for r in done if not r.ok]
    if rp.fuse and len(good) > 1:
        good = _fuse(good, by_id, fp, rp)
        if progress is not None:
            progress("recovery", len(order) + 1, len(order) + 1)
    good.sort(key=lambda r: min(r.tracks))
    labels = np.zeros(len(xyz), np.int32)
    cylinders, cyl_of = [], {}
    org = np.asarray(origin, dtype=np.float64)
    for cid, r in enumerate(good, start=1):
        fit = r.fit
        cylinders.append(Cylinder(id=cid, p0=fit.p0 + org, p1=fit.p1 + org, radius=float(fit.radius),
                                  orientation=r.orientation, n_points=int(fit.n_inliers), score=round(r.score, 6)))
        inl = r.points[fit.inliers]
        labels[inl[labels[inl] == 0]] = cid
        for t in r.tracks:
            cyl_of[t] = cid
    return RecoveryResult(cylinders, cyl_of, labels, failures)


def _fuse(good: list[Recovered], by_id: dict[int, Track], fp: _FramePoints, rp: RecoveryParams) -> list[Recovered]:
    """Merge fragments of one cylinder until no pair is fusable (each merge is fitted again)."""
    items = list(good)
    changed = True
    while changed:
        changed = False
        for i in range(len(items)):
            for j in range(i + 1, len(items)):
                a, b = items[i], items[j]
                if not _fusable(a.fit, b.fit, rp.max_gap):
                    continue
                idx = np.union1d(a.points, b.points)
                merged = _fit(idx, [by_id[t] for t in a.tracks + b.tracks], fp, rp)
                if merged.ok and merged.fit.rms <= 1.5 * max(a.fit.rms, b.fit.rms) + 0.002:
                    items[i] = merged
                    del items[j]
                    changed = True
                    break
            if changed:
                break
    return items
