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
from dataclasses import dataclass, field, replace

import numpy as np

from slicetrack.detection.cylinder_checks import across_axis, across_frame, arc_and_flatness, arc_clusters, \
    axial_radial, flange_breaks, interior_share, out_of_round, radius_change, sector_of
from slicetrack.detection.mdp import Track
from slicetrack.errors import ParameterError
from slicetrack.geometry.cylinder_fit import CylinderFit, CylinderFitParams, circle_fit_2d, fit_cylinder
from slicetrack.geometry.cylinders import Cylinder
from slicetrack.slicing.mapping import SliceMapping

__all__ = ["RecoveryParams", "Recovered", "RecoveryResult", "track_points", "recover_track", "recover_sequence",
           "join_failed_strips", "recover_boxes", "recovered_cylinders",
           "recover_tracks", "fuse", "assemble", "reject_rms_outliers", "reject_out_of_round", "reject_filled",
           "refuse_misfits",
           "flange_breaks", "radius_change", "arc_and_flatness"]
# flange_breaks, radius_change and arc_and_flatness live in cylinder_checks; re-exported here


@dataclass(frozen=True)
class RecoveryParams:
    """Options of the 3D recovery.

    Parameters
    ----------
    margin : int
        Pixels added around each box when gathering its points.
    min_points : int
        Tracks with fewer points are not fitted, and a fit (or a piece cut at a flange) with fewer
        inliers is a failure (at 5 % noise a 0.4 m piece of clutter was kept on 13 inliers of its
        39 points; the fewest a true cylinder of medium plant 12 had was 181).
    max_radius : float
        Fits with a larger radius are failures, m.
    min_length_over_radius : float
        A fitted cylinder shorter than this many radii is a failure (a sphere's cap, a blob).
    min_length : float
        A fitted cylinder shorter than this is a failure, m (3 slices of the default interval:
        shorter runs are mostly caps, fittings, pieces of equipment and the stubs of pipes beside a
        flange or a tee; at 5 % noise, 0.3 rather than 0.25 took the false detections of medium
        seeds 12 and 777 from 3 to 0 and from 7 to 6 without losing a cylinder).
    max_rms_fraction : float
        A fit whose inlier RMS exceeds this fraction of its radius (plus 5 mm) is a failure.
    max_radius_change : float
        A fit whose distance from the axis changes along it by more than this fraction of its radius
        (plus 2 mm) between its middle and end thirds is a failure (spheres, cones, reducers).
    min_arc_deg, min_flatness : float
        A fit whose inliers cover less than this arc around the axis and that a plane fits nearly
        as well (plane rms under ``min_flatness`` times the cylinder's) is a flat patch (a platform
        or a beam in a strip), not a cylinder.
    max_flat_any_arc : float
        Whatever the arc, a fit that a plane fits about as well (plane rms under this times the
        cylinder's) is not a cylinder: the curvature is not in its points (at 5 % noise a 1.07 m
        circle through the arcs of two rack pipes 0.41 m apart covered 220 degrees at a ratio of
        1.0; the true cylinders of medium plant 12 are at 4.5 or more at 5 %, 2.9 at 10 %).
    max_radius_over_box : float
        A track's cylinder may not be wider than its boxes: its radius is at most this times half
        the largest narrow side of its boxes (plus two pixels); wider fits span several objects.
    rms_outlier_factor : float
        Fits whose rms / radius exceeds this times the median over the scene's fits (plus 0.5 mm) are
        refused (0: off); see :func:`reject_rms_outliers`. 2 again since the floor below: 2 had
        refused clean fits of 0.25 m rack pipes at 0 % noise, whose bands held 5 mm of clutter (0.02
        radii, the scene's median 0.007), which the floor now keeps, and 3 let through thin box
        edges at 10 % noise (0.15-0.17 radii, the scene's median 0.054). On medium plant 12 at 0-10 %
        noise no true cylinder's fit came above 0.86 of the bar at 2.
    rms_outlier_floor : float
        The bar of :func:`reject_rms_outliers` is never under this many radii. In a noise-free
        scan the median is a millimetre or two, and 3 times it refused pipes whose inlier bands hold
        a few millimetres of a tee's, a flange's or a support's points: at 0 % noise medium plant 12
        lost four true cylinders at 0.016-0.029 radii, while the misfits the rule is for (a circle
        through three rack pipes, a pipe's cap) were at 0.036 and 0.040.
    max_out_of_round, out_of_round_noise : float
        A fit whose surface departs from its circle (:func:`out_of_round`) by more than
        ``max_out_of_round`` radii plus ``out_of_round_noise`` times the noise is refused: a box, an
        I-beam, two objects. The noise term keeps noisy scans' true pipes (whose fits bend towards the
        scatter: 0.3 of the noise at 10 %) from the bar; see :func:`reject_out_of_round`.
    max_interior_share : float
        A fit with more points deep inside its circle than this share of its inliers is refused
        (:func:`reject_filled`; 0: off).
    fuse : bool
        Fuse fragments of one cylinder.
    max_gap : float
        Largest gap along the axis between two fragments that are fused, m (a rack pipe hides behind
        others for metres: on medium plants, pieces of one 17 m pipe were found 6.2 m apart, their
        axes within a millimetre of each other's).
    split_at_flanges : bool
        Cut a run where a wider ring surrounds it (a flange: the truth's cylinders end there).
    min_piece : float
        Shortest piece a cut leaves, m.
    max_flange_pipe_radius : float
        Only runs of a smaller radius are cut at flanges (pipes; a vessel's nozzles are not flanges).
    one_object : bool
        Fit again on one pipe a circle that passes through the arcs of two pipes side by side (see
        :func:`_one_object`).
    min_cluster_share : float
        The second arc holds at least this share of the fit's inliers.
    max_part_radius : float
        The larger arc's own circle is at most this times the fit's radius.
    min_end_share : float
        A track's first and last frames are left out, and the run fitted again, while under this
        share of their points are the fit's inliers (0: off): a track born on a tee or a flange
        and bridged to the pipe by association, or one that ran past the pipe's end, brings another
        object's points at its ends (medium plant 12's pipe 56, r 0.2 m, was refused for the rms
        of five bridged frames below it). Invariant tracks only: a variant track's frames cross
        its pipe, its ends are not at its first and last slices.
    other_side_points : int
        Points the fit started on the other side of an arc is tried on first (see
        :func:`_other_side`).
    join_strips : bool
        Fit again, as one track, variant tracks of one pipe some of which failed alone (see
        :func:`join_failed_strips`).
    join_gap, join_cover, join_reach : int, float, float
        Two variant tracks are of one pipe when their boxes, grown by ``join_reach`` pixels, overlap
        by ``join_cover`` of the smaller in a frame both are in, or where one ends and the other
        begins at most ``join_gap`` frames later (strips a few pixels thin, a few pixels apart:
        3 % noise, medium plant 777, a 0.3 m pipe's tracks overlapped by 0.33 ungrown).
    extend_share, extend_gap : float, int
        A run along the slicing axis is followed past its track's first and last frames, a frame at
        a time, through frames holding on the fitted surface at least ``extend_share`` of the
        inliers a track frame holds (median) around half as many sectors, over at most
        ``extend_gap`` frames without, and up to a frame with as many points off the surface as on
        it within a flange's reach, around it (``extend_share`` 0: off); see :func:`extend_run`.
    fit : CylinderFitParams
    """

    margin: int = 1
    min_points: int = 30
    max_radius: float = 3.0
    min_length_over_radius: float = 1.0
    min_length: float = 0.3
    max_rms_fraction: float = 0.25
    max_radius_change: float = 0.04
    min_arc_deg: float = 150.0
    min_flatness: float = 6.0
    max_flat_any_arc: float = 2.0
    max_radius_over_box: float = 1.5
    rms_outlier_factor: float = 2.0
    rms_outlier_floor: float = 0.03
    max_out_of_round: float = 0.025
    out_of_round_noise: float = 0.15
    max_interior_share: float = 0.08
    fuse: bool = True
    max_gap: float = 8.0
    split_at_flanges: bool = True
    min_piece: float = 0.1
    max_flange_pipe_radius: float = 0.3
    one_object: bool = True
    min_cluster_share: float = 0.1
    max_part_radius: float = 0.85
    min_end_share: float = 0.3
    extend_share: float = 0.3
    extend_gap: int = 5
    other_side_points: int = 2000
    join_strips: bool = True
    join_gap: int = 2
    join_cover: float = 0.5
    join_reach: float = 3.0
    fit: CylinderFitParams = field(default_factory=CylinderFitParams)

    def __post_init__(self) -> None:
        if self.margin < 0 or self.min_points < 3 or not self.max_radius > 0 or self.max_gap < 0:
            raise ParameterError("margin >= 0, min_points >= 3, max_radius > 0 and max_gap >= 0 are required")
        if self.other_side_points < 50:
            raise ParameterError(f"other_side_points >= 50 is required (got {self.other_side_points})")
        if self.join_gap < 0 or not 0 < self.join_cover <= 1 or self.join_reach < 0:
            raise ParameterError(f"join_gap >= 0, 0 < join_cover <= 1 and join_reach >= 0 are required (got "
                                 f"{self.join_gap}, {self.join_cover}, {self.join_reach})")


@dataclass(frozen=True, eq=False)
class Recovered:
    """The outcome for one track (or a fused group of tracks).

    Attributes
    ----------
    tracks : tuple of (str, int)
        ``(sequence, track id)`` of the tracks behind it.
    fit : CylinderFit or None
    points : (n,) int64
        Indices into the cloud of the points the fit saw (its inliers are ``points[fit.inliers]``).
    reason : str
        Why there is no cylinder ("" when there is one).
    orientation : str
    score : float
        Mean proposal score of its boxes.
    breaks : (k, 3) float64
        Positions on the axis where a wider ring (a flange) surrounds the run, inside it (where it
        was cut) or at an end: fragments are not fused across them.
    """

    tracks: tuple[tuple[str, int], ...]
    fit: CylinderFit | None
    points: np.ndarray
    reason: str = ""
    orientation: str = ""
    score: float = 0.0
    breaks: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def ok(self) -> bool:
        return not self.reason

    @property
    def sequence(self) -> str:
        return self.tracks[0][0] if self.tracks else ""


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

    CELL = 32           # pixels a side of the cells :meth:`near` indexes a frame's points by
    KEEP_FRAMES = 8     # frames whose points (:meth:`get`) are kept
    KEEP_CELLS = 24     # ... and whose cells (:meth:`near`): a few times a track's probes past its ends

    def __init__(self, xyz: np.ndarray, mapping: SliceMapping, offsets: np.ndarray, indices: np.ndarray) -> None:
        self.xyz, self.mapping, self.offsets, self.indices = xyz, mapping, offsets, indices
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._cells: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def near(self, frame: int, col: float, row: float, reach: float) -> np.ndarray:
        """Indices of frame ``frame``'s points within ``reach`` pixels of (``col``, ``row``) in both
        directions, increasing.

        The frame's points are sorted into cells of :attr:`CELL` pixels once (4 bytes a point), so
        a probe reads only the cells it overlaps: the floor's frame holds millions of points.
        """
        m, c = self.mapping, self.CELL
        ncol = m.width // c + 1
        hit = self._cells.get(frame)
        if hit is None:
            idx, cc, rr = self.get(frame)
            key = np.clip(rr, 0, m.height - 1) // c * ncol + np.clip(cc, 0, m.width - 1) // c
            order = np.argsort(key, kind="stable")
            hit = (idx[order].astype(np.int32 if len(self.xyz) < 2 ** 31 else np.int64),
                   np.searchsorted(key[order], np.arange(ncol * (m.height // c + 1) + 1)))
            if len(self._cells) >= self.KEEP_CELLS:            # the oldest frame goes
                self._cells.pop(next(iter(self._cells)))
            self._cells[frame] = hit
        pts, starts = hit
        if col + reach < 0 or row + reach < 0 or col - reach > m.width or row - reach > m.height:
            return np.zeros(0, np.int64)
        c0, c1 = (int(np.clip(np.floor(v / c), 0, (m.width - 1) // c)) for v in (col - reach, col + reach))
        r0, r1 = (int(np.clip(np.floor(v / c), 0, (m.height - 1) // c)) for v in (row - reach, row + reach))
        parts = [pts[starts[rc * ncol + c0]:starts[rc * ncol + c1 + 1]] for rc in range(r0, r1 + 1)]
        cand = np.sort(np.concatenate(parts).astype(np.int64)) if parts else np.zeros(0, np.int64)
        if not len(cand):
            return cand
        p = np.asarray(self.xyz[cand], dtype=np.float64)
        cc = np.floor((p @ m.u - m.a_min) / m.pixel)
        rr = np.floor((m.b_max - p @ m.v) / m.pixel)
        return cand[(np.abs(cc - col) <= reach) & (np.abs(rr - row) <= reach)]

    def get(self, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hit = self._cache.get(frame)
        if hit is None:
            idx = np.asarray(self.indices[self.offsets[frame - 1]:self.offsets[frame]], dtype=np.int64)
            m = self.mapping
            p = np.asarray(self.xyz[idx], dtype=np.float64)    # relative to the cloud's origin, as slicing saw them
            col = np.floor((p @ m.u - m.a_min) / m.pixel).astype(np.int64)
            row = np.floor((m.b_max - p @ m.v) / m.pixel).astype(np.int64)
            hit = (idx, col, row)
            if len(self._cache) >= self.KEEP_FRAMES:
                self._cache.pop(next(iter(self._cache)))
            self._cache[frame] = hit
        return hit


def track_points(track: Track, frame_points: _FramePoints, *, margin: int = 1, grow: float = 0.0,
                 frames: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Indices of the cloud's points inside a track's boxes (each in its own frame), increasing.

    Parameters
    ----------
    margin : int
        Pixels added on every side.
    grow : float
        Each side grown by this fraction of the box's size too (the ring of a flange is wider than
        its pipe's box).
    frames : bool
        Also return the frame of each point ((n,) int64; a slab holds each point once).
    """
    out, fr = [], []
    for f, (left, top, w, h) in zip(track.frames.tolist(), track.boxes):
        idx, col, row = frame_points.get(int(f))
        mx, my = margin + grow * w, margin + grow * h
        c0, r0 = left - 1 - mx, top - 1 - my
        inside = (col >= c0) & (col < left - 1 + w + mx) & (row >= r0) & (row < top - 1 + h + my)
        out.append(idx[inside])
        fr.append(np.full(int(inside.sum()), int(f), np.int64))
    if not out:
        return (np.zeros(0, np.int64), np.zeros(0, np.int64)) if frames else np.zeros(0, np.int64)
    idx, first = np.unique(np.concatenate(out), return_index=True)
    return (idx, np.concatenate(fr)[first]) if frames else idx


def end_frames_off(frames: np.ndarray, point_frames: np.ndarray, inlier: np.ndarray, min_share: float,
                   *, min_points: int = 5, keep: int = 3) -> tuple[int, int]:
    """How many of a track's first and last frames to leave out: those whose points are under
    ``min_share`` inliers of the fit, from each end inwards (frames with fewer than ``min_points``
    points are passed over, at least ``keep`` frames with points stay, and nothing is left out when
    no frame agrees with the fit).

    Parameters
    ----------
    frames : (m,) int
        The track's frames, in order.
    point_frames, inlier : (n,) int, (n,) bool
        Each fitted point's frame and whether it is an inlier.
    """
    order = np.asarray(frames, np.int64)
    pos = np.searchsorted(order, point_frames)
    n = np.bincount(pos, minlength=len(order))
    good = np.bincount(pos, weights=inlier.astype(float), minlength=len(order))
    counted = n >= min_points
    bad = counted & (good < min_share * np.maximum(n, 1))
    seen = np.flatnonzero(counted)
    if len(seen) <= keep or bad[seen].all():           # a fit no frame agrees with is no better cut
        return 0, 0
    lo = 0
    while lo < len(seen) - keep and bad[seen[lo]]:
        lo += 1
    hi = len(seen)
    while hi - lo > keep and bad[seen[hi - 1]]:
        hi -= 1
    if lo == 0 and hi == len(seen):
        return 0, 0
    first = seen[lo - 1] + 1 if lo else 0                  # frames up to the last bad one at each end
    last = seen[hi] if hi < len(seen) else len(order)
    return int(first), int(len(order) - last)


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
    # a strip: the axis lies along the strip, in the slice plane: the points' principal direction there
    b = track.boxes
    q = pts - pts.mean(axis=0)
    cov = np.cov(np.stack([q @ mapping.u, q @ mapping.v])) if len(q) > 2 else np.eye(2)
    _, v = np.linalg.eigh(cov)
    d2 = v[:, -1]
    axis = d2[0] * mapping.u + d2[1] * mapping.v
    radius = float((np.minimum(b[:, 2], b[:, 3]) * px).max()) / 2
    return axis, pts.mean(axis=0), max(radius, px)


def recover_track(track: Track, frame_points: _FramePoints, *, params: RecoveryParams | None = None,
                  sequence: str = "", key: tuple[tuple[str, int], ...] | None = None,
                  start: tuple[np.ndarray, np.ndarray, float] | None = None) -> list[Recovered]:
    """Gather a track's points and fit its cylinder; split it where a flange cuts the run.

    ``key`` names the tracks behind the result (``((sequence, track.id),)`` when None; a track
    joined from several gives theirs). ``start`` is ``(axis, point on it, radius)`` to start the fit
    from instead of the boxes' guess.

    Returns
    -------
    list of Recovered
        One item, or several when the run is cut (each piece fitted on its own); an item with a
        ``reason`` is a failure.
    """
    rp = params or RecoveryParams()
    known = np.zeros((0, 3))                                    # flanges found before a trim
    frames = np.asarray(track.frames)                           # the track's own, before a trim
    idx, point_frames = track_points(track, frame_points, margin=rp.margin, frames=True)
    key = key or ((sequence, int(track.id)),)
    score = float(np.mean(track.scores))
    if len(idx) < rp.min_points:
        return [Recovered(key, None, idx, f"{len(idx)} points in its boxes (fewer than {rp.min_points})",
                          track.orientation, score)]
    xyz = frame_points.xyz
    pts = np.asarray(xyz[idx], dtype=np.float64)
    axis, centre, radius = start if start is not None else _initial(track, pts, frame_points.mapping)
    rec = _fit(idx, xyz, key, track.orientation, score, rp, axis=axis, centre=centre, radius=radius)
    if rec.ok and rp.min_end_share > 0 and not track.variant:
        # (a variant track's frames cross its pipe: its first and last slices graze the pipe's
        # sides, they do not reach past its ends)
        # the fit's points and inliers are those it kept (one object of several): their frames
        pf = point_frames[np.searchsorted(idx, rec.points)]
        head, tail = end_frames_off(track.frames, pf, rec.fit.inliers, rp.min_end_share)
        if (head or tail) and rp.split_at_flanges and rec.fit.radius <= rp.max_flange_pipe_radius:
            # a flange's slice holds few of the pipe's inliers too, and may be among the frames
            # left out: the flanges are looked for on the whole run, and kept with what is left
            wide = track_points(track, frame_points, margin=rp.margin, grow=1.0)
            brk = flange_breaks(rec.fit, np.asarray(xyz[wide], dtype=np.float64))
            known = rec.fit.p0 + brk[:, None] * rec.fit.axis
        if head or tail:
            trimmed = _trimmed(track, head, tail)
            again = _fit(track_points(trimmed, frame_points, margin=rp.margin), xyz, key, track.orientation,
                         score, rp, axis=rec.fit.axis, centre=rec.fit.p0, radius=rec.fit.radius)
            if again.ok:                   # the checks below and the flange cuts read the trimmed track
                rec, track = again, trimmed
    if rec.ok:
        px = frame_points.mapping.pixel
        widest = float(np.minimum(track.boxes[:, 2], track.boxes[:, 3]).max()) * px
        if rec.fit.radius > rp.max_radius_over_box * widest / 2 + 2 * px:
            return [replace(rec, reason=f"radius {rec.fit.radius:.3f} m wider than its boxes "
                                        f"({widest:.3f} m across): several objects")]
    around = np.zeros(0, np.int64)
    if rec.ok and rp.extend_share > 0:
        rec, around = extend_run(rec, frames, frame_points, rp)
    if not rec.ok or not rp.split_at_flanges:
        return [rec]
    # the flanges are looked for around the frames the run was followed into too
    wide = np.union1d(track_points(track, frame_points, margin=rp.margin, grow=1.0), around)
    return _split(rec, wide, xyz, rp, known=known)


def extend_run(rec: Recovered, frames: np.ndarray, frame_points: _FramePoints,
               params: RecoveryParams | None = None) -> tuple[Recovered, np.ndarray]:
    """Follow a fitted run along the slicing axis past the frames its track covered.

    A track is lost where the proposals miss a few slices of its pipe (occlusion, a thin or tilted
    pipe), and its cylinder covers part of the pipe: at 3 % noise on medium plant 777 four of six
    false detections were such runs, a third or less of their pipe. Beyond the track's first and last
    frames (``frames``: the track's own, before any trim), each next frame is read where the axis
    crosses it: it continues the run when its points on the fitted surface (within
    ``max(2.5 rms, 0.1 r, a pixel)``) number ``extend_share`` of the median inliers of a track frame
    and cover half as many of 12 sectors around the axis; up to ``extend_gap`` frames in a row may
    hold fewer (a pipe hidden for 0.4 m behind another, then seen at half its density: medium plant
    777's pipe 74), and a frame with as many points off the surface as on it within 2.2 radii, in
    four of 12 sectors or more (a flange's ring, another object around it), ends it; a tee's branch
    on one side does not (the truth's pipe goes on through a tee), and an elbow's turn leaves the
    surface empty. The run is fitted again on its points and the new ones, and kept when that fit
    is as good (rms under 1.5 times the old plus 2 mm). Runs more than 60 degrees from the slicing
    axis are left as they are: their frames do not step along them.

    Parameters
    ----------
    rec : Recovered
        A successful fit of a track.
    frames : (k,) int
        The track's frames.
    frame_points : _FramePoints
    params : RecoveryParams, optional

    Returns
    -------
    rec : Recovered
        ``rec`` or its longer fit.
    around : (m,) int64
        The points within 2.2 radii of the axis in the frames it was followed into (where the
        flanges of the longer run are looked for), increasing; empty when it was not extended.
    """
    rp = params or RecoveryParams()
    fit, m = rec.fit, frame_points.mapping
    a, d = fit.axis, np.asarray(m.axis, float)
    cos = abs(float(a @ d))
    none = np.zeros(0, np.int64)
    if cos < 0.5 or not len(frames):
        return rec, none
    xyz = frame_points.xyz
    inl = np.asarray(xyz[rec.points[fit.inliers]], dtype=np.float64)
    inl_frames = m.frame_of_c(inl @ d)
    _, _, ang = axial_radial(inl, fit)
    sec = sector_of(ang)
    own = [f for f in np.unique(inl_frames) if f > 0]
    if not own:
        return rec, none
    per_frame = np.array([int((inl_frames == f).sum()) for f in own])
    sectors = np.array([len(np.unique(sec[inl_frames == f])) for f in own])
    need_n, need_s = max(rp.extend_share * float(np.median(per_frame)), 5.0), 0.5 * float(np.median(sectors))
    r = fit.radius
    band = max(2.5 * fit.rms, 0.1 * r, m.pixel)
    reach_px = (2.2 * r + 0.01) / cos / m.pixel + 2
    added, near = [], []
    for step, start in ((-1, int(np.min(frames)) - 1), (1, int(np.max(frames)) + 1)):
        k, gap = start, 0
        while 1 <= k <= m.frames and gap <= rp.extend_gap:
            # where the axis crosses frame k's plane, in its pixels
            centre = fit.p0 + a * ((float(m.frame_c(k)) - float(fit.p0 @ d)) / float(a @ d))
            col0, row0 = (centre @ m.u - m.a_min) / m.pixel, (m.b_max - centre @ m.v) / m.pixel
            cand = frame_points.near(k, col0, row0, reach_px)
            _, rho, ang_k = axial_radial(np.asarray(xyz[cand], dtype=np.float64), fit)
            on = np.abs(rho - r) < band
            off = (rho >= r + band) & (rho <= 2.2 * r + 0.01)
            sec_k = sector_of(ang_k)
            if off.sum() >= max(on.sum(), 5) and len(np.unique(sec_k[off])) >= 4:
                break                             # a ring around it: a flange, or another object
            n_sec = len(np.unique(sec_k[on]))
            if on.sum() < need_n or n_sec < need_s:
                gap += 1                          # hidden behind something, or the pipe's end
            else:
                added.append(cand[on])
                near.append(cand[rho <= 2.2 * r + 0.01])
                gap = 0
            k += step
    if not added:
        return rec, none
    idx = np.union1d(rec.points, np.concatenate(added))
    longer = _fit(idx, xyz, rec.tracks, rec.orientation, rec.score, rp, axis=a, centre=fit.p0, radius=r)
    if longer.ok and longer.fit.length > fit.length and longer.fit.rms <= 1.5 * fit.rms + 0.002:
        return longer, np.unique(np.concatenate(near))
    return rec, none


def _trimmed(track: Track, head: int, tail: int) -> Track:
    """``track`` without its first ``head`` and last ``tail`` frames."""
    sl = slice(head, len(track.frames) - tail)
    return replace(track, frames=track.frames[sl], boxes=track.boxes[sl], scores=track.scores[sl],
                   online=track.online[sl])


def _fit(idx: np.ndarray, xyz: np.ndarray, key, orientation: str, score: float, rp: RecoveryParams, *,
         axis=None, centre=None, radius=None) -> Recovered:
    if len(idx) < rp.min_points:
        return Recovered(key, None, idx, f"{len(idx)} points (fewer than {rp.min_points})", orientation, score)
    pts = np.asarray(xyz[idx], dtype=np.float64)
    fit = fit_cylinder(pts, axis=axis, centre=centre, radius=radius, params=rp.fit)
    if not fit.ok and axis is not None:        # a bad start: the fit's own initial guess
        fit = fit_cylinder(pts, params=rp.fit)
    if not fit.ok:
        return Recovered(key, fit, idx, f"fit failed: {fit.reason}", orientation, score)
    fit = _other_side(fit, pts, rp)
    if rp.one_object:
        single = _one_object(fit, pts, rp)
        if single is not None:
            fit, sel = single
            idx, pts = idx[sel], pts[sel]
    return Recovered(key, fit, idx, shape_failure(fit, pts, rp), orientation, score)


def shape_failure(fit: CylinderFit, pts: np.ndarray, params: RecoveryParams | None = None) -> str:
    """Why a fit is not a cylinder ("" when nothing speaks against it): too few inliers, too wide,
    too short, too noisy, flat (a plane fits its inliers nearly as well) or tapering.

    Parameters
    ----------
    fit : CylinderFit
        A successful fit of ``pts``.
    pts : (n, 3) float64
        The points it was fitted on (``fit.inliers`` indexes them).
    params : RecoveryParams, optional
    """
    rp = params or RecoveryParams()
    if fit.n_inliers < rp.min_points:
        return f"{fit.n_inliers} inliers (fewer than {rp.min_points})"
    if fit.radius > rp.max_radius:
        return f"radius {fit.radius:.3f} m above {rp.max_radius} m"
    if fit.length < max(rp.min_length_over_radius * fit.radius, rp.min_length):
        return f"length {fit.length:.3f} m under {rp.min_length} m or {rp.min_length_over_radius} radii"
    if fit.rms > rp.max_rms_fraction * fit.radius + 0.005:
        return f"rms {fit.rms:.4f} m: not a cylinder"
    arc, flat = arc_and_flatness(fit, pts[fit.inliers])
    if (arc < rp.min_arc_deg and flat < rp.min_flatness) or flat < rp.max_flat_any_arc:
        return (f"a {arc:.0f} degree arc that a plane fits nearly as well (plane / cylinder rms "
                f"{flat:.1f}): flat, not a cylinder")
    change = radius_change(fit, pts)
    if change > rp.max_radius_change * fit.radius + 0.002:
        return f"radius changes by {change:.3f} m along the axis: not a cylinder (a sphere, a cone)"
    return ""


def _other_side(fit: CylinderFit, pts: np.ndarray, rp: RecoveryParams) -> CylinderFit:
    """The better of ``fit`` and a fit started on the other side of its points.

    A scanner sees one side of a pipe; an arc can be fitted by a circle on its concave side (the
    pipe) or, touching its crest, by one on its convex side. The second start mirrors the axis
    through the crest (the circle's point towards the inliers' centroid); the fit with more
    inliers, then the smaller rms, is kept.

    The second start is tried on ``other_side_points`` of the points, evenly spread, and fitted on
    all of them only when it holds more of them as inliers than ``fit`` does: the fit from the
    mirrored start is the slow one (many steps from a poor start, on up to 20 000 points), and
    most of the time it loses (medium plant 777, 3 % noise: 123 of the recovery's 147 s, under a
    profiler, were spent there).
    """
    inl = pts[fit.inliers]
    if len(inl) < 3:
        return fit
    a = fit.axis
    c = inl.mean(axis=0) - fit.p0
    u = c - (c @ a) * a
    n = float(np.linalg.norm(u))
    if n < 0.05 * fit.radius:          # a full ring: its centroid sits on the axis, there is no other side
        return fit
    centre = fit.p0 + 2 * fit.radius * u / n
    if len(pts) > rp.other_side_points:
        probe = fit_cylinder(pts[np.linspace(0, len(pts) - 1, rp.other_side_points).astype(np.int64)],
                             axis=a, centre=centre, radius=fit.radius, params=rp.fit)
        if not probe.ok or _inliers_of(probe, pts, rp.fit) <= fit.n_inliers:
            return fit
        a, centre = probe.axis, probe.p0
    other = fit_cylinder(pts, axis=a, centre=centre, radius=fit.radius, params=rp.fit)
    if other.ok and (other.n_inliers, -other.rms) > (fit.n_inliers, -fit.rms):
        return other
    return fit


def _inliers_of(fit: CylinderFit, pts: np.ndarray, params: CylinderFitParams) -> int:
    """How many of ``pts`` ((n, 3)) are inliers of ``fit`` by the fit's own rule."""
    _, rho, _ = axial_radial(pts, fit)
    return int((np.abs(rho - fit.radius) <= params.inlier_threshold(fit.radius)).sum())


def _one_object(fit: CylinderFit, pts: np.ndarray, rp: RecoveryParams) -> tuple[CylinderFit, np.ndarray] | None:
    """A fit again on one pipe when its inliers lie on the arcs of two pipes side by side.

    In a pipe rack a circle can pass through the arcs of two neighbouring pipes with as many
    inliers as either pipe's own circle. The inliers are clustered across the axis
    (:func:`~slicetrack.detection.cylinder_checks.arc_clusters`). When the two largest clusters
    each hold at least ``min_cluster_share`` of them and each is fitted by a circle of its own
    (rms under 15 % of its radius), the larger cluster's smaller than the fit's (under
    ``max_part_radius`` of it), and those two circles are disjoint (two pipes cannot overlap; the
    arcs of one vessel seen from two sides give overlapping circles, however badly a short arc fixes
    its radius), the points nearer the larger cluster's circle than the other's are fitted again
    (then the other's, when that fit fails).

    Returns
    -------
    (fit, keep) or None
        The new fit and the (n,) bool of ``pts`` it was fitted on; None when the fit stands.
    """
    inl = pts[fit.inliers]
    if len(inl) < 2 * rp.min_points:
        return None
    lab, xy = arc_clusters(fit, inl)
    counts = np.bincount(lab)
    if len(counts) < 2 or counts[1] < max(rp.min_cluster_share * len(lab), rp.min_points):
        return None
    circles = []
    for k in (0, 1):
        cx, cy, rk, rms = circle_fit_2d(xy[lab == k])
        if not (np.isfinite(rk) and rms <= 0.15 * rk) or (k == 0 and rk > rp.max_part_radius * fit.radius):
            return None
        circles.append((cx, cy, rk))
    (x0, y0, r0), (x1, y1, r1) = circles
    if np.hypot(x1 - x0, y1 - y0) < 0.9 * (r0 + r1):
        return None
    a = fit.axis
    e1, e2 = across_frame(fit)
    across = across_axis(fit, pts)                     # the frame arc_clusters projected on
    off = np.stack([np.abs(np.hypot(across[:, 0] - cx, across[:, 1] - cy) - rk) for cx, cy, rk in circles])
    for k, (cx, cy, rk) in enumerate(circles):
        keep = (off[k] < 0.3 * rk) & (off[k] <= off[1 - k])      # each point to the nearer pipe
        if keep.sum() < rp.min_points:
            continue
        other = fit_cylinder(pts[keep], axis=a, centre=fit.p0 + cx * e1 + cy * e2, radius=rk, params=rp.fit)
        if other.ok:
            return other, keep
    return None


def _split(rec: Recovered, wide: np.ndarray, xyz: np.ndarray, rp: RecoveryParams, *,
           known: np.ndarray | None = None) -> list[Recovered]:
    """Cut a fitted run at its flanges (those found among ``wide`` points and the ``known`` ones,
    (k, 3) points found before the run's ends were trimmed) and fit each piece again."""
    fit = rec.fit
    if fit.radius > rp.max_flange_pipe_radius:
        return [rec]
    brk = flange_breaks(fit, np.asarray(xyz[wide], dtype=np.float64))
    if known is not None and len(known):
        t = (np.asarray(known, float) - fit.p0) @ fit.axis
        new = np.all(np.abs(t[:, None] - brk[None, :]) > 0.05, axis=1)      # all True when brk is empty
        brk = np.unique(np.r_[brk, t[new]])
    return _cut_at(rec, brk, xyz, rp)


def _cut_at(rec: Recovered, brk: np.ndarray, xyz: np.ndarray, rp: RecoveryParams, *,
            keep_whole: bool = True) -> list[Recovered]:
    """Cut a fitted run at the flanges at axial positions ``brk`` (from ``rec.fit.p0``, increasing)
    and fit each piece again; every piece keeps all the flanges as its ``breaks``. When every piece
    is too short to stand, the run is the stubs of two pipes on either side of a flange and is
    returned as a failure (1 % noise, medium plant 12: a 0.67 m fit across the flange between
    pipes 61 and 62 was a false detection); when the pieces fail otherwise, the whole run
    (``keep_whole``) or nothing."""
    fit = rec.fit
    if not len(brk):
        return [rec]
    # every flange found is kept with the pieces, those at an end too: the run a track began at a
    # flange must not be fused across it with the track that ended there
    break_points = fit.p0 + brk[:, None] * fit.axis
    # a flange short of an end cuts the run too: what lies beyond it is the next pipe's (a track
    # that reached one slice past the flange), and a stub shorter than a piece is dropped
    inner = brk[(brk > rp.min_piece) & (brk < fit.length - rp.min_piece)]
    if not len(inner):
        return [replace(rec, breaks=break_points)]
    spans = np.diff(np.concatenate([[0.0], inner, [fit.length]])) - 0.06       # less the cut margins
    if np.all(spans < max(rp.min_length, rp.min_length_over_radius * fit.radius)):
        where = ", ".join(f"{v:.2f}" for v in inner)
        return [replace(rec, breaks=break_points, reason=f"a flange {where} m inside a {fit.length:.2f} m run "
                        "and no piece long enough: the stubs of two pipes")]
    pts = np.asarray(xyz[rec.points], dtype=np.float64)
    t, _, _ = axial_radial(pts, fit)
    edges = np.concatenate([[-np.inf], inner, [np.inf]])
    pieces = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (t >= lo + 0.03) & (t < hi - 0.03)
        part = _fit(rec.points[sel], xyz, rec.tracks, rec.orientation, rec.score, rp, axis=fit.axis,
                    centre=fit.p0, radius=fit.radius)
        if part.ok and part.fit.length >= rp.min_piece:
            pieces.append(replace(part, breaks=break_points))
    return pieces or ([replace(rec, breaks=break_points)] if keep_whole else [])


def recover_sequence(tracks: list[Track], xyz: np.ndarray, mapping: SliceMapping, offsets: np.ndarray,
                     indices: np.ndarray, *, params: RecoveryParams | None = None, sequence: str = "",
                     progress: Callable[[str, int, int], None] | None = None
                     ) -> tuple[list[Recovered], list[Recovered]]:
    """Fit every track of one sequence: ``(cylinders, failures)`` (not yet fused). Variant tracks
    of one pipe, some of which fail alone, are then fitted as one (:func:`join_failed_strips`)."""
    rp = params or RecoveryParams()
    fp = _FramePoints(xyz, mapping, offsets, indices)
    order = sorted(range(len(tracks)), key=lambda i: int(tracks[i].frames[0]))   # keeps the frame cache warm
    good, bad = [], []
    for k, i in enumerate(order):
        for r in recover_track(tracks[i], fp, params=rp, sequence=sequence):
            (good if r.ok else bad).append(r)
        if progress is not None:
            progress("recovery", k + 1, len(order))
    if rp.join_strips:
        good, bad = join_failed_strips(tracks, good, bad, fp, params=rp, sequence=sequence)
    return good, bad


def _box_cover(a: np.ndarray, b: np.ndarray, reach: float = 0.0) -> float:
    """Overlap of two ``left, top, w, h`` boxes, each grown by ``reach`` pixels on every side, over
    the smaller one's (grown) area."""
    w = min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]) + 2 * reach
    h = min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]) + 2 * reach
    if w <= 0 or h <= 0:
        return 0.0
    smaller = min((a[2] + 2 * reach) * (a[3] + 2 * reach), (b[2] + 2 * reach) * (b[3] + 2 * reach))
    return float(w * h / max(smaller, 1e-9))


def _holds(pieces: list[Recovered], others: list[Recovered], share: float = 0.5) -> bool:
    """Whether the inliers of ``pieces`` hold at least ``share`` of each of ``others``' inliers."""
    if not others:
        return True
    held = np.concatenate([r.points[r.fit.inliers] for r in pieces])
    return all(np.isin(o.points[o.fit.inliers], held).mean() >= share for o in others)


def join_failed_strips(tracks: list[Track], good: list[Recovered], bad: list[Recovered],
                       frame_points: _FramePoints, *, params: RecoveryParams | None = None,
                       sequence: str = "") -> tuple[list[Recovered], list[Recovered]]:
    """Fit as one track the variant tracks of one pipe when some of them fail alone.

    The slices cross a pipe near parallel to them one chord at a time: its strips widen to the
    diameter at the axis' height and narrow again. Where the tracker loses such a pipe for a slice
    or two, or follows bands of it side by side over the same frames, each track holds a band of
    its surface, an arc that a plane fits nearly as well or whose width seems to change along the
    axis, and the pieces fail (3 % noise, medium plant 12: the horizontal tank of r 0.7 m came as
    four tracks, two of them "flat" and two "tapering"; a 17 m pipe of r 0.2 m as three).

    Variant tracks of one sequence are joined when their boxes, grown by ``join_reach`` pixels,
    overlap by ``join_cover`` of the smaller in a frame both are in, or when one begins at most
    ``join_gap`` frames after the other ends with the boxes there overlapping as much. Each group
    of two or more with a failed track among them is fitted as one track (:func:`recover_track`),
    started from the boxes' guess, then from each member's own fit. When every piece of that fit
    stands, and when some members stood alone its inliers hold at least half the inliers of each
    of them (the same surface, not a neighbour the group took in: on medium plant 777 a 0.3 m
    pipe's top band, alone, was fitted as a 0.05 m cylinder) and its rms, in radii, is under 1.5
    times the cleanest one's plus 0.005 (at 1 % noise, medium plant 12, a 0.125 m pipe's clean fit
    of 0.01 radii, joined with a failed track and a noisy 0.048 radii fit beside it, became a fit of
    0.041 radii that the scene's rms bar refused; at 5 % the horizontal tank's bands fitted alone as
    pipes of 0.13 and 0.19 m at 0.06 radii, the tank at 0.043) and it is round
    (:func:`reject_out_of_round`: at 3 % two 0.08 m pipes on one line, each fitted alone, were
    joined with a failed track beside them into fits the roundness check refused), it replaces the
    members' results.

    Parameters
    ----------
    tracks : list of Track
        The sequence's tracks.
    good, bad : list of Recovered
        What :func:`recover_track` gave for them: fits and failures.
    frame_points : _FramePoints
    params : RecoveryParams, optional
    sequence : str

    Returns
    -------
    (good, bad) : list of Recovered, list of Recovered
        With the groups' fits in place of their members' results.
    """
    rp = params or RecoveryParams()
    results: dict[int, list[Recovered]] = {}
    for r in good + bad:
        if len(r.tracks) == 1 and r.tracks[0][0] == sequence:
            results.setdefault(int(r.tracks[0][1]), []).append(r)
    failed = {tid for tid, rs in results.items() if not any(r.ok for r in rs)}
    cand = sorted((t for t in tracks if t.variant and int(t.id) in results),
                  key=lambda t: (int(t.frames[0]), int(t.id)))
    if len(cand) < 2 or not failed:
        return good, bad
    parent = list(range(len(cand)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    reach = rp.join_reach
    for i, a in enumerate(cand):
        last = int(a.frames[-1])
        for j in range(i + 1, len(cand)):
            b = cand[j]
            first = int(b.frames[0])
            if first > last + rp.join_gap + 1:
                break
            if first > last:            # one after the other: where the first ends
                touch = _box_cover(a.boxes[-1], b.boxes[0], reach) >= rp.join_cover
            else:                       # side by side: in some frame both are in
                _, ia, ib = np.intersect1d(a.frames, b.frames, return_indices=True)
                touch = any(_box_cover(a.boxes[p], b.boxes[q], reach) >= rp.join_cover for p, q in zip(ia, ib))
            if touch:
                parent[root(j)] = root(i)
    groups: dict[int, list[Track]] = {}
    for i, t in enumerate(cand):
        groups.setdefault(root(i), []).append(t)
    replaced: set[int] = set()
    joined: list[Recovered] = []
    for members in groups.values():
        ids = [int(t.id) for t in members]
        if len(members) < 2 or not failed.intersection(ids):
            continue
        frames = np.concatenate([t.frames for t in members])
        order = np.argsort(frames, kind="stable")
        one = Track(ids[0], True, frames[order], np.concatenate([t.boxes for t in members])[order],
                    np.concatenate([t.scores for t in members])[order],
                    np.concatenate([t.online for t in members])[order], members[-1].ended)
        key = tuple((sequence, i) for i in ids)
        fits = [r.fit for i in ids for r in results[i] if r.fit is not None and r.fit.ok]
        stood = [r for i in ids for r in results[i] if r.ok]
        bar = 1.5 * min(r.fit.rms / r.fit.radius for r in stood) + 0.005 if stood else np.inf
        # the boxes' guess, then each member's own fit, the one of most inliers first (the widest
        # box of a group is the likelier to hold a neighbour's points)
        starts = [None] + [(f.axis, f.p0, f.radius) for f in sorted(fits, key=lambda f: -f.n_inliers)]
        for start in starts:
            result = recover_track(one, frame_points, params=rp, sequence=sequence, key=key, start=start)
            if (result and all(r.ok for r in result) and _holds(result, stood)
                    and all(r.fit.rms / r.fit.radius <= bar for r in result)
                    and not (stood and reject_out_of_round(result, frame_points.xyz, rp)[1])):
                joined.extend(result)
                replaced.update(ids)
                break
    if not replaced:
        return good, bad

    def kept(rs: list[Recovered]) -> list[Recovered]:
        return [r for r in rs if not (len(r.tracks) == 1 and r.tracks[0][0] == sequence
                                      and int(r.tracks[0][1]) in replaced)]
    return kept(good) + joined, kept(bad)


def recover_boxes(frames: np.ndarray, boxes: np.ndarray, xyz: np.ndarray, mapping: SliceMapping,
                  offsets: np.ndarray, indices: np.ndarray, *, orientation: str, scores: np.ndarray | None = None,
                  track_id: int = 0, sequence: str = "", params: RecoveryParams | None = None) -> list[Recovered]:
    """Fit the cylinder of one track given as boxes (a track a person corrected or drew).

    The person's frames are the run's: it is not followed past them (``extend_share`` is 0 here,
    whatever ``params`` say; a track ended by hand at a pipe's half must give half the pipe).

    Parameters
    ----------
    frames : (n,) int
        Consecutive or not, ascending.
    boxes : (n, 4) float
        ``left, top, width, height`` (MOT convention) per frame.
    xyz : (N, 3) float32 or float64
        The cloud relative to ``mapping.origin`` (the indices of ``points.npz`` point into it).
    mapping : SliceMapping
    offsets, indices : arrays of ``points.npz``
    orientation : {"invariant", "variant"}
    scores : (n,) float, optional
        Per box (1 when None).
    track_id : int
    sequence : str
    params : RecoveryParams, optional

    Returns
    -------
    list of Recovered
        As :func:`recover_track`: one item (a failure has a ``reason``) or the pieces of a run cut at
        flanges.
    """
    frames = np.asarray(frames, dtype=np.int64).reshape(-1)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if len(frames) != len(boxes) or not len(frames):
        raise ParameterError(f"recover_boxes: {len(frames)} frames and {len(boxes)} boxes (need as many, >= 1)")
    if orientation not in ("invariant", "variant"):
        raise ParameterError(f"orientation {orientation!r}: expected invariant or variant")
    order = np.argsort(frames, kind="stable")
    sc = np.ones(len(frames)) if scores is None else np.asarray(scores, dtype=np.float64).reshape(-1)
    track = Track(int(track_id), orientation == "variant", frames[order], boxes[order], sc[order],
                  np.ones(len(frames), bool), None)
    rp = replace(params or RecoveryParams(), extend_share=0.0)
    return recover_track(track, _FramePoints(xyz, mapping, offsets, indices), params=rp, sequence=sequence)


def recovered_cylinders(recovered: list[Recovered], origin: np.ndarray) -> list[Cylinder]:
    """The successful items of :func:`recover_boxes` as cylinders in input coordinates (ids 1..)."""
    org = np.asarray(origin, dtype=np.float64)
    out = []
    for r in (r for r in recovered if r.ok):
        f = r.fit
        out.append(Cylinder(id=len(out) + 1, p0=f.p0 + org, p1=f.p1 + org, radius=float(f.radius),
                            orientation=r.orientation, n_points=int(f.n_inliers), score=round(r.score, 6)))
    return out


def reject_rms_outliers(recovered: list[Recovered], params: RecoveryParams | None = None
                        ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: fits whose rms is far above the scene's own (a box edge or a rail fitted
    as a thin cylinder, a cylinder through several objects).

    Noise differs from scan to scan, so the bar is the median of rms / radius over the fitted
    cylinders (most of them pipes), times ``rms_outlier_factor`` but at least ``rms_outlier_floor``,
    plus 0.5 mm; with fewer than 5 fits nothing is refused.
    """
    rp = params or RecoveryParams()
    good = [r for r in recovered if r.ok]
    if rp.rms_outlier_factor <= 0 or len(good) < 5:
        return good, []
    median = float(np.median([r.fit.rms / max(r.fit.radius, 1e-9) for r in good]))
    bar = max(rp.rms_outlier_factor * median, rp.rms_outlier_floor)
    why = (f"{rp.rms_outlier_factor:g} x the scene's median {median:.3f}" if bar > rp.rms_outlier_floor
           else f"the floor of {rp.rms_outlier_floor:g} (the scene's median {median:.3f})")

    def reason(r: Recovered) -> str:
        if r.fit.rms <= bar * r.fit.radius + 0.0005:
            return ""
        return f"rms {r.fit.rms * 1000:.1f} mm = {r.fit.rms / max(r.fit.radius, 1e-9):.3f} radii, above {why}"

    return _refuse_where(good, reason)


def _refuse_where(recovered: list[Recovered], reason: Callable[[Recovered], str]
                  ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: the fits ``reason`` gives no reason against, and the others with it."""
    kept, refused = [], []
    for r in recovered:
        why = reason(r)
        if why:
            refused.append(replace(r, reason=why))
        else:
            kept.append(r)
    return kept, refused


def reject_out_of_round(recovered: list[Recovered], xyz: np.ndarray, params: RecoveryParams | None = None
                        ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: fits whose surface is not round (:func:`out_of_round` of their points).

    A pump's box fitted as a 0.4 m cylinder, an I-beam column as an 8 cm pipe, a circle through a
    pipe and the beam it rests on: at 5 % noise their points sit 0.05-0.13 radii off the circle in
    the core of the arc, a pipe's under 0.011. The rms cannot tell them apart in noisy scans (the
    inliers' band caps it); the sectors' medians can (noise averages out of them, a shape does not).
    ``max_out_of_round`` <= 0 turns it off.

    Parameters
    ----------
    recovered : list of Recovered
    xyz : (N, 3)
        The cloud the fits' ``points`` index.
    params : RecoveryParams, optional
    """
    rp = params or RecoveryParams()
    good = [r for r in recovered if r.ok]
    if rp.max_out_of_round <= 0:
        return good, []

    def reason(r: Recovered) -> str:
        departure, noise = out_of_round(r.fit, np.asarray(xyz[r.points], dtype=np.float64))
        bar = rp.max_out_of_round * r.fit.radius + rp.out_of_round_noise * noise
        if departure <= bar:
            return ""
        return f"out of round: the surface departs {departure * 1000:.1f} mm from the circle, above {bar * 1000:.1f} mm"

    return _refuse_where(good, reason)


def reject_filled(recovered: list[Recovered], xyz: np.ndarray, params: RecoveryParams | None = None
                  ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: fits whose circle holds points deep inside (:func:`interior_share` of
    their points over ``max_interior_share``).

    At 10 % noise, circles fitted to the thick band of an I-beam's flange plate (2-7 cm radii,
    metres long), to a short stub beside a pipe, and through the arcs of two rack pipes (a 0.12 m
    circle between pipes of 5-6.5 cm, 16.6 m long) passed every other check. On medium plants 12
    (0, 3, 10 %) and 777 (3, 10 %) they held 0.13-0.60 points deep inside per inlier, the fits of
    true cylinders at most 0.037 (a 5 cm pipe at 10 %).

    Parameters
    ----------
    recovered : list of Recovered
    xyz : (N, 3)
        The cloud the fits' ``points`` index.
    params : RecoveryParams, optional
    """
    rp = params or RecoveryParams()
    good = [r for r in recovered if r.ok]
    if rp.max_interior_share <= 0:
        return good, []

    def reason(r: Recovered) -> str:
        share = interior_share(r.fit, np.asarray(xyz[r.points], dtype=np.float64))
        if share <= rp.max_interior_share:
            return ""
        return (f"filled: {share:.2f} points per inlier lie 0.4 radii or more inside the circle "
                f"(above {rp.max_interior_share:.2f})")

    return _refuse_where(good, reason)


def refuse_misfits(recovered: list[Recovered], xyz: np.ndarray, params: RecoveryParams | None = None
                   ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: the scene-wide checks of the fused fits, :func:`reject_rms_outliers`,
    :func:`reject_out_of_round` and :func:`reject_filled`."""
    kept, refused = reject_rms_outliers(recovered, params)
    kept, round_refused = reject_out_of_round(kept, xyz, params)
    kept, filled = reject_filled(kept, xyz, params)
    return kept, refused + round_refused + filled


def assemble(recovered: list[Recovered], origin: np.ndarray, n_points: int
             ) -> tuple[list[Cylinder], np.ndarray, dict[tuple[str, int], int]]:
    """Cylinders (ids 1.. in order of their first track), per-point labels and track -> cylinder."""
    good = sorted(recovered, key=lambda r: (r.sequence, min(t for _, t in r.tracks)))
    labels = np.zeros(n_points, np.int32)
    cylinders, cyl_of = [], {}
    org = np.asarray(origin, dtype=np.float64)
    for cid, r in enumerate(good, start=1):
        fit = r.fit
        cylinders.append(Cylinder(id=cid, p0=fit.p0 + org, p1=fit.p1 + org, radius=float(fit.radius),
                                  orientation=r.orientation, n_points=int(fit.n_inliers), score=round(r.score, 6)))
        inl = r.points[fit.inliers]
        labels[inl[labels[inl] == 0]] = cid
        for key in r.tracks:
            cyl_of.setdefault(key, cid)
    return cylinders, labels, cyl_of


def recover_tracks(tracks: list[Track], xyz: np.ndarray, origin: np.ndarray, mapping: SliceMapping,
                   offsets: np.ndarray, indices: np.ndarray, *, params: RecoveryParams | None = None,
                   progress: Callable[[str, int, int], None] | None = None) -> RecoveryResult:
    """Cylinders of every track of one sequence, fused and labelled.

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
    """
    rp = params or RecoveryParams()
    good, bad = recover_sequence(tracks, xyz, mapping, offsets, indices, params=rp, progress=progress)
    if rp.fuse:
        good = fuse(good, rp, xyz=xyz, failures=bad)
    good, refused = refuse_misfits(good, xyz, rp)
    cylinders, labels, cyl_of = assemble(good, origin, len(xyz))
    bad = bad + refused
    return RecoveryResult(cylinders, {t: c for (_, t), c in cyl_of.items()}, labels, bad)


def _fusable(a: Recovered, b: Recovered, max_gap: float, min_piece: float) -> bool:
    """Whether two fits are pieces of one cylinder: parallel, of one radius, on one line, at most
    ``max_gap`` apart, and with no flange either found between them or inside what their union
    would be (more than ``min_piece`` from its ends: the pieces were cut there, and a fit that
    overlaps both would otherwise join them across it)."""
    fa, fb = a.fit, b.fit
    ax, bx = fa.axis, fb.axis
    if abs(float(ax @ bx)) < np.cos(np.radians(5.0)):
        return False
    r = max(fa.radius, fb.radius)
    if abs(fa.radius - fb.radius) > max(0.15 * r, 0.01):
        return False
    reach = max(r / 2, 0.03)

    def dist_to_line(p, q0, d):
        v = p - q0
        return float(np.linalg.norm(v - (v @ d) * d))

    # the shorter one's ends near the longer one's line: a short piece's own axis is the less sure
    # (at 10 % noise a 0.46 m piece's 2.7 degrees put the far end of the 2 m run it continued 0.11 m
    # off its line)
    long_, short_ = (fa, fb) if fa.length >= fb.length else (fb, fa)
    if max(dist_to_line(short_.p0, long_.p0, long_.axis), dist_to_line(short_.p1, long_.p0, long_.axis)) > reach:
        return False
    ta = sorted([0.0, float((fa.p1 - fa.p0) @ ax)])
    tb = sorted([float((fb.p0 - fa.p0) @ ax), float((fb.p1 - fa.p0) @ ax)])
    gap = max(tb[0] - ta[1], ta[0] - tb[1])
    if gap > max_gap:
        return False
    lo_u, hi_u = min(ta[0], tb[0]), max(ta[1], tb[1])
    for brk in (a.breaks, b.breaks):
        if len(brk):
            tk = (brk - fa.p0) @ ax
            if np.any((tk > lo_u + min_piece) & (tk < hi_u - min_piece)):
                return False
    overlap = min(ta[1], tb[1]) - max(ta[0], tb[0])
    if overlap >= 0.5 * min(ta[1] - ta[0], tb[1] - tb[0]):
        return True                                    # one cylinder found twice
    # fragments end to end: never across a flange either of them found
    lo, hi = sorted((min(ta[1], tb[1]), max(ta[0], tb[0])))   # the gap between them, along a's axis
    for brk in (a.breaks, b.breaks):
        if len(brk):
            tk = (brk - fa.p0) @ ax
            if np.any((tk >= lo - 0.06) & (tk <= hi + 0.06)):
                return False
    return True


def _merge(a: Recovered, b: Recovered, idx: np.ndarray, xyz: np.ndarray, rp: RecoveryParams) -> Recovered | None:
    """One fit of two fragments on the points ``idx``, started from the one with more inliers; None
    when it fails or is noisier than 1.5 times the noisier fragment (plus 2 mm)."""
    big = a if a.fit.n_inliers >= b.fit.n_inliers else b
    merged = _fit(idx, xyz, a.tracks + b.tracks, big.orientation, (a.score + b.score) / 2, rp,
                  axis=big.fit.axis, centre=big.fit.p0, radius=big.fit.radius)
    ok = merged.ok and merged.fit.rms <= 1.5 * max(a.fit.rms, b.fit.rms) + 0.002
    return merged if ok else None


def cut_at_shared_flanges(recovered: list[Recovered], xyz: np.ndarray, params: RecoveryParams | None = None,
                          *, failures: list[Recovered] | None = None) -> list[Recovered]:
    """Cut each fit at the flanges that the fits on its line found and it did not.

    Two tracks often follow one pipe over a flange, and only one of them finds it (the other's
    boxes miss its ring, or its slabs do): the one that spans the flange would join the pipes on
    either side. A flange counts for a fit when a parallel fit (within 5 degrees) found it within
    ``max(r / 2, 0.03)`` of its axis and more than ``min_piece`` inside its ends; the pieces are
    fitted again as :func:`_split` does, and keep every flange they were cut at. A fit none of
    whose pieces stands is dropped (1 % noise, medium plant 12: a 0.67 m fit across the flange
    between pipes 61 and 62, both found by other fits, was a false detection).

    Parameters
    ----------
    recovered : list of Recovered
        Successful fits (failures are dropped).
    xyz : (N, 3)
        The cloud the fits' ``points`` index.
    params : RecoveryParams, optional
    failures : list of Recovered, optional
        The fits dropped are appended to it, with their reasons.
    """
    rp = params or RecoveryParams()
    items = [r for r in recovered if r.ok]
    if not rp.split_at_flanges:
        return items
    out = []
    for i, r in enumerate(items):
        fit = r.fit
        if fit.radius > rp.max_flange_pipe_radius:
            out.append(r)
            continue
        foreign = [o.breaks for j, o in enumerate(items)
                   if j != i and len(o.breaks) and abs(float(o.fit.axis @ fit.axis)) >= np.cos(np.radians(5.0))]
        if not foreign:
            out.append(r)
            continue
        pts = np.concatenate(foreign)
        t = (pts - fit.p0) @ fit.axis
        off = np.linalg.norm(pts - fit.p0 - np.outer(t, fit.axis), axis=1)
        own = (np.asarray(r.breaks, float) - fit.p0) @ fit.axis if len(r.breaks) else np.zeros(0)
        new = ((off < max(fit.radius / 2, 0.03)) & (t > rp.min_piece) & (t < fit.length - rp.min_piece)
               & np.all(np.abs(t[:, None] - own[None, :]) > 0.05, axis=1))
        if not new.any():
            out.append(r)
            continue
        brk = np.unique(np.r_[own, t[new]])
        # pieces too short to stand are the stubs of the pipes on either side, which the fits that
        # found the flange hold: the run across it goes
        pieces = _cut_at(r, brk, xyz, rp, keep_whole=False)
        kept = [p for p in pieces if p.ok]
        if not kept and failures is not None:
            where = ", ".join(f"{v:.2f}" for v in t[new])
            failures.append(next((p for p in pieces if not p.ok), None) or replace(
                r, reason=f"cut at the flanges parallel fits found ({where} m along it) and no piece stands"))
        out.extend(kept)
    return out


def fuse(recovered: list[Recovered], params: RecoveryParams | None = None, *, xyz: np.ndarray | None = None,
         failures: list[Recovered] | None = None) -> list[Recovered]:
    """Merge fragments of one cylinder (and the same cylinder seen along several axes) until no
    pair is fusable; each merge is fitted again on the union of their points. Fits are first cut at
    the flanges the fits on their line found (:func:`cut_at_shared_flanges`; those it drops are
    appended to ``failures`` when it is given)."""
    rp = params or RecoveryParams()
    items = [r for r in recovered if r.ok]
    if xyz is None or len(items) < 2:
        return items
    items = cut_at_shared_flanges(items, xyz, rp, failures=failures)
    changed = True
    while changed:
        changed = False
        for i in range(len(items)):
            for j in range(i + 1, len(items)):
                a, b = items[i], items[j]
                if not _fusable(a, b, rp.max_gap, rp.min_piece):
                    continue
                # all their points; when the clutter in both tracks' boxes pulls that fit off the
                # pipe (fragments metres apart on a rack), their inliers alone
                merged = (_merge(a, b, np.union1d(a.points, b.points), xyz, rp)
                          or _merge(a, b, np.union1d(a.points[a.fit.inliers], b.points[b.fit.inliers]), xyz, rp))
                if merged is not None:
                    items[i] = replace(merged, breaks=np.concatenate([a.breaks, b.breaks]))
                    del items[j]
                    changed = True
                    break
            if changed:
                break
    return items
