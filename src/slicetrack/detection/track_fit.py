"""One track's cylinder: its boxes back to the cloud's points, the fit and its checks, the cuts at
flanges.

Each box of a track selects, through ``points.npz``, the points of its frame whose pixel lies in
the box (the mapping of ``slices.json``; :class:`FramePoints`, :func:`track_points`). The fit
(:func:`slicetrack.geometry.cylinder_fit.fit_cylinder`, soft-L1 least squares) starts, for an
invariant track, from the line through the box centres in 3D and half the boxes' smaller side as
the radius; for a variant track (a strip in the slice plane), from the strip's long direction in
the slice plane and the largest width the strip reaches over its frames (the chord of a pipe cut
near its axis is its diameter). The ends are the inliers' extent along the axis. A degenerate fit
is a returned failure with its reason (:func:`shape_failure` adds the shape checks), never an
exception. :func:`recover_track` also trims frames that hold another object at a track's ends,
follows a run past its track (:func:`extend_run`) and cuts it at its flanges
(:func:`cut_at_flanges`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from slicetrack.detection.cylinder_checks import across_axis, across_frame, arc_and_flatness, arc_clusters, \
    axial_radial, flange_breaks, head_ends, out_of_round, radius_change, sector_of
from slicetrack.detection.gathered import CHUNK, gather64, gathered_mean
from slicetrack.detection.heap import trim_heap
from slicetrack.detection.mdp import Track
from slicetrack.detection.recovered import Recovered, RecoveryParams
from slicetrack.geometry.cylinder_fit import CylinderFit, CylinderFitParams, circle_along_sample, circle_fit_2d, \
    fit_cylinder
from slicetrack.geometry.orientation import orientation_of
from slicetrack.slicing.kernels import point_pixels
from slicetrack.slicing.mapping import SliceMapping

__all__ = ["FramePoints", "track_points", "end_frames_off", "recover_track", "extend_run", "fit_points",
           "trimmed_track", "without_stray_ends", "without_heads", "shape_failure", "roundness", "cut_at_flanges",
           "unique_indices", "union_indices"]


def unique_indices(a: np.ndarray, *, return_index: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The distinct values of ``a``, increasing (and with ``return_index``, where each first occurs),
    as :func:`numpy.unique` gives them, by a sort and a comparison of neighbours: numpy's own hashes
    integers, which took 38 of the large plant's 384 s of recovery on millions of point indices."""
    a = np.asarray(a).ravel()
    if not return_index:
        return _distinct_in_place(a.copy())
    order = np.argsort(a, kind="stable")
    s = a[order]
    keep = np.ones(len(s), bool)
    keep[1:] = s[1:] != s[:-1]
    return s[keep], order[keep]


def union_indices(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The sorted union of two index arrays (:func:`numpy.union1d`, by a sort of their concatenation
    in place and a comparison of neighbours)."""
    return _distinct_in_place(np.concatenate([np.asarray(a).ravel(), np.asarray(b).ravel()]))


def _distinct_in_place(a: np.ndarray) -> np.ndarray:
    """The distinct values of ``a`` (which it sorts: an array of the caller's own), increasing."""
    a.sort(kind="stable")                  # timsort: the runs of sorted indices are merged, not sorted again
    if len(a) < 2:
        return a
    same = a[1:] == a[:-1]
    if not same.any():
        return a
    keep = np.ones(len(a), bool)
    keep[1:] = ~same
    return a[keep]


def axis_pixel(fit: CylinderFit, mapping: SliceMapping, c: float) -> tuple[float, float]:
    """``(col, row)`` (continuous pixels) where a fit's axis crosses the plane at ``c`` along the
    slicing axis (the axis must not lie in that plane)."""
    d = mapping.axis
    q = fit.p0 + fit.axis * ((c - float(fit.p0 @ d)) / float(fit.axis @ d))
    return (q @ mapping.u - mapping.a_min) / mapping.pixel, (mapping.b_max - q @ mapping.v) / mapping.pixel


class FramePoints:
    """Per frame, the indices and pixel coordinates of its points.

    The slicer orders a frame's points by pixel row (:func:`~slicetrack.slicing.kernels.order_by_row`),
    so the points of a box are those of one run of rows: :meth:`rows` finds where each row starts
    (one pass over the frame, 8 bytes a row kept), and :func:`track_points` and :meth:`near` compute
    the pixels of that run only. A frame that is not so ordered (a ``points.npz`` written before)
    is read whole, through :meth:`get` and its cache. A track's passes sweep more frames than that
    cache keeps, so on medium plant 12 every frame was computed 32 times over.
    """

    CELL = 32           # pixels a side of the cells :meth:`near` indexes a frame's points by
    KEEP_FRAMES = 12    # frames whose points (:meth:`get`) are kept, the least recently read going first
    KEEP_CELLS = 24     # ... and whose cells (:meth:`near`): a few times a track's probes past its ends

    def __init__(self, xyz: np.ndarray, mapping: SliceMapping, offsets: np.ndarray, indices: np.ndarray, *,
                 between: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.xyz, self.mapping, self.offsets, self.indices = xyz, mapping, offsets, indices
        self._basis = np.stack([mapping.u, mapping.v, mapping.axis]).astype(np.float64)
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._cells: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._rows: dict[int, np.ndarray | None] = {}
        #: the points between the slabs (``offsets, indices`` of
        #: :func:`~slicetrack.slicing.slicer.between_slices`) as frames of their own: gap ``g`` lies
        #: between frames ``g`` and ``g + 1``
        self.between = None if between is None else FramePoints(xyz, mapping, *between)

    def along(self, fit: CylinderFit, *, reach: float, beyond: float = 0.05, max_tilt: float = 30.0) -> np.ndarray:
        """Indices of the points between the slabs within ``reach`` metres of a fit's axis (measured
        across the slicing axis), over its length and ``beyond`` past each end; increasing.

        Empty without the gaps' points, or for a fit tilted more than ``max_tilt`` degrees from the
        slicing axis: the slabs cut such a pipe along its length, and see its rings themselves.
        """
        if self.between is None:
            return np.zeros(0, np.int64)
        m = self.mapping
        cos = abs(float(fit.axis @ m.axis))
        if cos < np.cos(np.radians(max_tilt)):
            return np.zeros(0, np.int64)
        p0 = fit.p0 - beyond * fit.axis
        p1 = fit.p1 + beyond * fit.axis
        c0, c1 = sorted((float(p0 @ m.axis), float(p1 @ m.axis)))
        # gap g spans c_min + (g + 0.5) * interval -+ (interval / 2 - half_width)
        g0 = max(1, int(np.floor((c0 - m.c_min) / m.interval - 0.5)))
        g1 = min(m.frames, int(np.ceil((c1 - m.c_min) / m.interval - 0.5)))
        # the axis drifts across a gap's thickness when tilted
        drift = np.sqrt(max(0.0, 1 - cos * cos)) / max(cos, 1e-9) * (m.interval / 2 - m.half_width)
        out = []
        for g in range(g0, g1 + 1):
            col, row = axis_pixel(fit, m, m.c_min + (g + 0.5) * m.interval)
            out.append(self.between.near(g, col, row, (reach + drift) / m.pixel + 1))
        if not out:
            return np.zeros(0, np.int64)
        idx = np.concatenate(out)
        if not len(idx):
            return idx
        t, off, _ = axial_radial(self.xyz[idx], fit, angles=False)
        return idx[(off <= reach) & (t >= -beyond) & (t <= fit.length + beyond)]

    def around(self, fit: CylinderFit, *, reach: float, beyond: float = 0.05) -> np.ndarray:
        """Indices of the points of every slab, and of the gaps between them when kept, within
        ``reach`` metres of a fit's axis, over its length and ``beyond`` past each end; increasing.

        Each frame (and gap) near enough to the axis is read once, in the rectangle of pixels that
        holds the part of the axis within ``reach`` of it, grown by ``reach`` (:meth:`rect`); the
        points are then kept by their distance from the axis. Meant for runs across the slicing
        axis, which cross few frames: along one, :meth:`along` and the track's boxes are cheaper.
        """
        m = self.mapping
        a, d = fit.axis, np.asarray(m.axis, np.float64)
        p0 = fit.p0 - beyond * a
        length = fit.length + 2 * beyond
        c0, ad = float(p0 @ d), float(a @ d)
        lo_c, hi_c = sorted((c0, c0 + ad * length))
        grow = reach / m.pixel + 1
        out = []
        for source, centre, half in ((self, 0.0, m.half_width), (self.between, 0.5 * m.interval,
                                                                 0.5 * m.interval - m.half_width)):
            if source is None:
                continue
            k0 = max(1, int(np.ceil((lo_c - reach - half - m.c_min - centre) / m.interval)))
            k1 = min(m.frames, int(np.floor((hi_c + reach + half - m.c_min - centre) / m.interval)))
            for k in range(k0, k1 + 1):
                plane = m.c_min + k * m.interval + centre
                # the stretch of the axis within reach of this plane (all of it for a level axis)
                if abs(ad) > 1e-9:
                    ta, tb = sorted(((plane - reach - half - c0) / ad, (plane + reach + half - c0) / ad))
                    ta, tb = max(ta, 0.0), min(tb, length)
                    if ta > tb:
                        continue
                else:
                    ta, tb = 0.0, length
                ends = p0 + np.outer([ta, tb], a)
                col = (ends @ m.u - m.a_min) / m.pixel
                row = (m.b_max - ends @ m.v) / m.pixel
                out.append(source.rect(k, (col.min() - grow, col.max() + grow), (row.min() - grow, row.max() + grow)))
        if not out:
            return np.zeros(0, np.int64)
        idx = unique_indices(np.concatenate(out))
        if not len(idx):
            return idx
        t, off, _ = axial_radial(self.xyz[idx], fit, angles=False)
        return idx[(off <= reach) & (t >= -beyond) & (t <= fit.length + beyond)]

    def rect(self, frame: int, col_span: tuple[float, float], row_span: tuple[float, float]) -> np.ndarray:
        """Indices of frame ``frame``'s points whose pixel (clipped to the image, as the slicer
        clips it) lies in columns ``col_span[0] .. col_span[1]`` and rows ``row_span[0] ..
        row_span[1]`` (continuous pixel bounds), increasing. A frame ordered by row is read in the
        run of those rows only."""
        m = self.mapping
        (c_lo, c_hi), (r_lo, r_hi) = col_span, row_span
        if c_hi < 0 or r_hi < 0 or c_lo > m.width or r_lo > m.height:
            return np.zeros(0, np.int64)
        r0 = int(np.clip(np.floor(r_lo), 0, m.height - 1))
        r1 = int(np.clip(np.floor(r_hi), 0, m.height - 1))
        starts = self.rows(frame)
        idx = self.band(frame, starts, r0, r1) if starts is not None else self.get(frame)[0]
        cc, rr = self.pixels(idx)
        np.clip(cc, 0, m.width - 1, out=cc)
        np.clip(rr, 0, m.height - 1, out=rr)
        keep = (cc >= np.floor(c_lo)) & (cc <= np.floor(c_hi)) & (rr >= r0) & (rr <= r1)
        return np.sort(idx[keep].astype(np.int64))

    def gaps_of(self, track: Track, *, margin: int = 1, grow: float = 0.0) -> np.ndarray:
        """Indices of the points between the slabs inside a track's boxes, increasing (empty without
        the gaps' points).

        Gap ``g`` lies between frames ``g`` and ``g + 1``: its box is the one that holds the track's
        boxes in both (or the one of the frame beside it the track has), so the gaps before its
        first frame and after its last are read too. Boxes are grown as :func:`track_points` grows them.
        """
        if self.between is None or not len(track.frames):
            return np.zeros(0, np.int64)
        frames = np.asarray(track.frames, np.int64)
        box_of = {int(f): b for f, b in zip(frames.tolist(), np.asarray(track.boxes, np.float64))}
        gaps, boxes = [], []
        for g in range(max(1, int(frames[0]) - 1), min(self.mapping.frames, int(frames[-1])) + 1):
            have = [box_of[f] for f in (g, g + 1) if f in box_of]
            if not have:
                continue
            b = np.array(have)
            lo, hi = b[:, :2].min(axis=0), (b[:, :2] + b[:, 2:]).max(axis=0)
            gaps.append(g)
            boxes.append(np.r_[lo, hi - lo])
        if not gaps:
            return np.zeros(0, np.int64)
        n = len(gaps)
        in_gaps = Track(track.id, track.variant, np.array(gaps, np.int64), np.array(boxes), np.ones(n),
                        np.ones(n, bool), None)
        return track_points(in_gaps, self.between, margin=margin, grow=grow)

    def near(self, frame: int, col: float, row: float, reach: float) -> np.ndarray:
        """Indices of frame ``frame``'s points within ``reach`` pixels of (``col``, ``row``) in both
        directions, increasing.

        A probe reads only the cells of :attr:`CELL` pixels it overlaps (the floor's frame holds
        millions of points): in a frame ordered by row, the run of their rows; in another, its
        points sorted into cells once (4 bytes a point, for the :attr:`KEEP_CELLS` frames read last).
        """
        starts = self.rows(frame)
        if starts is not None:
            return self._near_in_rows(frame, starts, col, row, reach)
        m, c = self.mapping, self.CELL
        ncol = m.width // c + 1
        hit = self._cells.pop(frame, None)
        if hit is None:
            idx, cc, rr = self.get(frame)
            key = np.clip(rr, 0, m.height - 1) // c * ncol + np.clip(cc, 0, m.width - 1) // c
            order = np.argsort(key, kind="stable")
            hit = (idx[order].astype(np.int32 if len(self.xyz) < 2 ** 31 else np.int64),
                   np.searchsorted(key[order], np.arange(ncol * (m.height // c + 1) + 1)))
            if len(self._cells) >= self.KEEP_CELLS:            # the least recently read frame goes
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
        return self._near_filter(cand, col, row, reach)

    def _near_filter(self, cand: np.ndarray, col: float, row: float, reach: float) -> np.ndarray:
        m = self.mapping
        p = gather64(self.xyz, cand)
        cc = np.floor((p @ m.u - m.a_min) / m.pixel)
        rr = np.floor((m.b_max - p @ m.v) / m.pixel)
        return cand[(np.abs(cc - col) <= reach) & (np.abs(rr - row) <= reach)]

    def _near_in_rows(self, frame: int, starts: np.ndarray, col: float, row: float, reach: float) -> np.ndarray:
        """:meth:`near` of a frame ordered by row: the points of the cells it would read are those of
        their rows (one run) whose clipped column falls in their columns; the same points."""
        m, c = self.mapping, self.CELL
        if col + reach < 0 or row + reach < 0 or col - reach > m.width or row - reach > m.height:
            return np.zeros(0, np.int64)
        c0, c1 = (int(np.clip(np.floor(v / c), 0, (m.width - 1) // c)) for v in (col - reach, col + reach))
        r0, r1 = (int(np.clip(np.floor(v / c), 0, (m.height - 1) // c)) for v in (row - reach, row + reach))
        idx = self.band(frame, starts, r0 * c, min((r1 + 1) * c, m.height) - 1)
        cc, _ = self.pixels(idx)
        np.clip(cc, 0, m.width - 1, out=cc)
        cand = np.sort(idx[(cc >= c0 * c) & (cc < (c1 + 1) * c)].astype(np.int64))
        if not len(cand):
            return cand
        return self._near_filter(cand, col, row, reach)

    def rows(self, frame: int) -> np.ndarray | None:
        """(height + 1,) int64: where each pixel row of frame ``frame`` starts among its points (rows
        clipped to the image, as the slicer sorts them), or None when its points are not ordered by
        row. Found once per frame (its pixels computed once) and kept (8 bytes a row)."""
        if frame in self._rows:
            return self._rows[frame]
        idx = self.indices[self.offsets[frame - 1]:self.offsets[frame]]
        h = self.mapping.height
        row = self.pixels(idx)[1]                  # the columns go at once (the floor's frame: 3.5 M points)
        np.clip(row, 0, h - 1, out=row)
        ordered = len(row) < 2 or bool((row[1:] >= row[:-1]).all())
        # the rows searched in their own dtype: with int64 keys numpy made an int64 copy of them
        starts = np.searchsorted(row, np.arange(h + 1, dtype=row.dtype)) if ordered else None
        del row
        self._rows[frame] = starts
        return starts

    def band(self, frame: int, starts: np.ndarray, first: int, last: int) -> np.ndarray:
        """The points of frame ``frame`` whose clipped row is ``first`` .. ``last`` (inclusive; rows
        of :meth:`rows`): a view of the index."""
        h = self.mapping.height
        first, last = min(max(int(first), 0), h - 1), min(max(int(last), 0), h - 1)
        if last < first:
            return self.indices[:0]
        a = self.offsets[frame - 1]
        return self.indices[a + starts[first]:a + starts[last + 1]]

    def pixels(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(col, row), (n,) int32 each: the slicer's pixels of the points ``idx`` (not clipped)."""
        m = self.mapping
        col = np.empty(len(idx), np.int32)
        row = np.empty(len(idx), np.int32)
        point_pixels(np.asarray(self.xyz), idx, self._basis, float(m.a_min), float(m.b_max), float(m.pixel), col, row)
        return col, row

    def get(self, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(indices, col, row)`` of frame ``frame``'s points: (n,) of the index's dtype (int32 for
        a cloud under 2**31 points; a view of it, not a copy) and two (n,) int32.

        Kept for the :attr:`KEEP_FRAMES` frames read last (8 bytes a point). A track, its trims,
        the runs followed past it and the strips joined read the same frames again and again: with
        the oldest frame going first instead of the least recently read one, the large plant's
        frames were computed 58 times each, 83 of its 384 s of recovery.
        """
        hit = self._cache.pop(frame, None)
        if hit is None:
            idx = self.indices[self.offsets[frame - 1]:self.offsets[frame]]
            m = self.mapping
            # the slicer's own pixels of the points, in one compiled pass (no (n, 3) float64 copy):
            # a track's passes sweep more frames than are kept, so frames are computed again and
            # again (medium plant 12: 32 times each)
            col = np.empty(len(idx), np.int32)
            row = np.empty(len(idx), np.int32)
            point_pixels(np.asarray(self.xyz), idx, self._basis, float(m.a_min), float(m.b_max), float(m.pixel),
                         col, row)
            hit = (idx, col, row)
            if len(self._cache) >= self.KEEP_FRAMES:
                self._cache.pop(next(iter(self._cache)))
        self._cache[frame] = hit                                # the most recently read, last
        return hit


def track_points(track: Track, frame_points: FramePoints, *, margin: int = 1, grow: float = 0.0,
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
        Also return the frame of each point ((n,) int32; a slab holds each point once); the indices
        are then int32 when every one fits.
    """
    track_frames = np.asarray(track.frames, np.int64)
    if not len(track_frames):
        return (np.zeros(0, np.int32), np.zeros(0, np.int32)) if frames else np.zeros(0, np.int64)
    # with ``frames`` each index carries its frame's place in the track in its low bits, so one
    # sort of one array orders both (a track over the floor or a tank holds a million points: the
    # sorts of indices and of an order, and their copies, were 90 MB of the recovery's peak)
    bits = int(len(track_frames)).bit_length() if frames else 0
    out = []
    for slot, (f, (left, top, w, h)) in enumerate(zip(track_frames.tolist(), track.boxes)):
        mx, my = margin + grow * w, margin + grow * h
        c0, r0, r1 = left - 1 - mx, top - 1 - my, top - 1 + h + my
        starts = frame_points.rows(int(f))
        if starts is None:
            idx, col, row = frame_points.get(int(f))
        else:                   # the rows the box holds (clipped, so off-image points are tested too)
            idx = frame_points.band(int(f), starts, np.ceil(r0), np.ceil(r1) - 1)
            col, row = frame_points.pixels(idx)
        inside = (col >= c0) & (col < left - 1 + w + mx) & (row >= r0) & (row < r1)
        got = idx[inside]
        out.append((got.astype(np.int64) << bits) | slot if frames else got)
    a = np.concatenate(out)
    del out
    if not frames:
        return _distinct_in_place(a).astype(np.int64, copy=False)
    a.sort(kind="stable")
    point = a >> bits
    if len(a) > 1:
        same = point[1:] == point[:-1]              # a point of a frame a joined track holds twice
        if same.any():
            keep = np.ones(len(a), bool)
            keep[1:] = ~same                        # its first frame in the track's order, as before
            a, point = a[keep], point[keep]
    # int32 where they fit (as the slices' own index): 8 bytes a point held through the fit, not 16
    small = np.int32 if not len(point) or int(point[-1]) < 2**31 else np.int64
    a &= (1 << bits) - 1                            # each point's place in the track, in place
    return point.astype(small, copy=False), track_frames.astype(np.int32)[a]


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


def _initial(track: Track, xyz: np.ndarray, idx: np.ndarray, mapping: SliceMapping, rp: RecoveryParams | None = None
             ) -> tuple[np.ndarray | None, np.ndarray, float]:
    """(axis, centre, radius) to start the fit of the points ``xyz[idx]`` from.

    An invariant track starts from its boxes' centres and sizes. A variant track's axis lies along
    its strips, in the slice plane (the points' principal direction there); with
    ``rp.variant_circle_start`` its centre and radius are those of the circle its points make seen
    along that axis (each slice holds a chord of the pipe's cross-section, so the slices together
    sample its circle: a horizontal tank of r 0.9 m seen from one side in 14 z slices was started
    at r 0.125 m on its wall and fitted at r 0.57 m, and from its circle at 0.88 m). Where that circle
    is degenerate, or without the option, at the points' centroid with half the widest box's
    narrow side.

    The points are read a chunk at a time (:mod:`.gathered`): a group of strips joined held 830 000
    points, whose float64 copy, centred copy and projections held 0.6 times the cloud's xyz array.
    The values are those of the whole copy's numpy formulas, bit for bit.
    """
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
    n = len(idx)
    mean = gathered_mean(xyz, idx)
    if n > 2:
        uv = np.empty((2, n))                      # (q @ u, q @ v) of the centred points q, chunk by chunk
        for s in range(0, n, CHUNK):
            q = gather64(xyz, idx[s:s + CHUNK]) - mean
            uv[0, s:s + CHUNK] = q @ mapping.u
            uv[1, s:s + CHUNK] = q @ mapping.v
        # np.cov(uv) in place: its copy of the rows less their mean, their products over n - 1
        uv -= uv.mean(axis=1)[:, None]
        cov = np.dot(uv, uv.T.conj())
        cov *= np.true_divide(1, n - 1)
        del uv
    else:
        cov = np.eye(2)
    _, v = np.linalg.eigh(cov)
    d2 = v[:, -1]
    axis = d2[0] * mapping.u + d2[1] * mapping.v
    if rp is not None and rp.variant_circle_start and n >= rp.fit.min_points:
        # circle_along of the points, from the same sample of them
        a = np.asarray(axis, dtype=np.float64)
        sample = idx if n <= rp.fit.max_points else idx[np.linspace(0, n - 1, rp.fit.max_points).astype(np.int64)]
        circle = circle_along_sample(gather64(xyz, sample) - mean, mean, a / float(np.linalg.norm(a)), rp.fit)
        if circle is not None:
            return axis, circle[0], circle[1]
    radius = float((np.minimum(b[:, 2], b[:, 3]) * px).max()) / 2
    return axis, mean, max(radius, px)


def recover_track(track: Track, frame_points: FramePoints, *, params: RecoveryParams | None = None,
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
    axis, centre, radius = start if start is not None else _initial(track, xyz, idx, frame_points.mapping, rp)
    rec = fit_points(idx, xyz, key, track.orientation, score, rp, axis=axis, centre=centre, radius=radius)
    if rec.ok and track.variant and rp.refit_across_gaps > 0:
        before = rec
        rec = _refit_across_gaps(rec, idx, track, frame_points, rp)
        if rec is not before and rp.split_at_flanges and before.fit.radius <= rp.max_flange_pipe_radius:
            # the flanges are looked for on the fit before too: the gaps hold the faces of a
            # flange's discs, which draw the new fit wider and along into the next pipe, and its
            # ring then goes unseen (medium plant 29 at 3 %: a 0.25 m pipe fitted at 0.272 m
            # across its flange, the pipes on either side fused as one). They are measured from the
            # new radius, by the collar rule too: from the old, narrower one a tee's collar is a
            # ring (medium plant 28 at 3 %: a 0.125 m pipe fitted at 0.114 m, cut at its tee)
            known = _run_flanges(before.fit, track, frame_points, replace(rp, flange_not_collar=True),
                                 radius=rec.fit.radius)
    if rec.ok and rp.min_end_share > 0 and not track.variant:
        # (a variant track's frames cross its pipe: its first and last slices graze the pipe's
        # sides, they do not reach past its ends)
        # the fit's points and inliers are those it kept (one object of several): their frames
        pf = point_frames[np.searchsorted(idx, rec.points)]
        head, tail = end_frames_off(track.frames, pf, rec.fit.inliers, rp.min_end_share)
        if (head or tail) and rp.split_at_flanges and rec.fit.radius <= rp.max_flange_pipe_radius:
            # a flange's slice holds few of the pipe's inliers too, and may be among the frames
            # left out: the flanges are looked for on the whole run, and kept with what is left
            known = _run_flanges(rec.fit, track, frame_points, rp)
        if head or tail:
            trimmed = trimmed_track(track, head, tail)
            again = fit_points(track_points(trimmed, frame_points, margin=rp.margin), xyz, key, track.orientation,
                         score, rp, axis=rec.fit.axis, centre=rec.fit.p0, radius=rec.fit.radius)
            if again.ok:                   # the checks below and the flange cuts read the trimmed track
                rec, track = again, trimmed
    if rec.ok:
        wider = _wider_than_boxes(rec, track, frame_points.mapping, rp)
        if wider:
            return [replace(rec, reason=wider)]
    around = np.zeros(0, np.int64)
    if not rec.ok and rp.extend_short and rp.extend_share > 0 and _only_short(rec, xyz, rp):
        # a run too short for its radius only, a vessel the proposals lost after a few slices: follow it
        candidate = replace(rec, reason="")
        longer, near = extend_run(candidate, frames, frame_points, rp)
        if len(near) and not _wider_than_boxes(longer, track, frame_points.mapping, rp):   # followed, and it stands
            rec, around = longer, near
    elif rec.ok and rp.extend_share > 0:
        rec, around = extend_run(rec, frames, frame_points, rp)
    if not rec.ok or not rp.split_at_flanges:
        return [rec]
    # the flanges are looked for around the frames the run was followed into too, and among all the
    # points around a run across the slicing axis
    known = np.concatenate([known, _across_flanges(rec.fit, frame_points, rp)])
    return _split(rec, _ring_points(rec.fit, track, frame_points, rp, followed=around), xyz, rp, known=known)


def _refit_across_gaps(rec: Recovered, idx: np.ndarray, track: Track, frame_points: FramePoints,
                       rp: RecoveryParams) -> Recovered:
    """``rec`` (a standing fit of ``track``'s points ``idx``) fitted again with the points between
    the slabs in the track's boxes near its axis (``rp.refit_across_gaps``), when the fit lies
    across the slices; ``rec`` itself when it does not, when the gaps add no point, when a new fit
    fails, when it holds under ``rp.refit_keep_inliers`` of ``rec``'s inliers, when its radius is
    more than ``rp.refit_max_growth`` times the old one, or within ``rp.refit_min_change`` of it."""
    fit = rec.fit
    if abs(float(fit.axis @ frame_points.mapping.axis)) >= _ACROSS_COS:
        return rec
    gaps = frame_points.gaps_of(track, margin=rp.margin)
    if not len(gaps):
        return rec
    xyz = frame_points.xyz
    gap_pts = gather64(xyz, gaps)

    def around(f: CylinderFit) -> np.ndarray:
        """All the gaps' points within the reach of ``f``'s axis (not only those on its surface:
        the checks of a fit's shape must see what is off it, as they do in the slabs)."""
        _, off, _ = axial_radial(gap_pts, f, angles=False)
        return gaps[off <= rp.refit_across_gaps * f.radius + 0.02]

    near = around(fit)
    if not len(near):
        return rec
    again = fit_points(union_indices(idx, near), xyz, rec.tracks, rec.orientation, rec.score, rp,
                       axis=fit.axis, centre=fit.p0, radius=fit.radius)
    if not again.ok:
        return rec
    # the gaps' points gathered again around the new axis
    again = fit_points(union_indices(idx, around(again.fit)), xyz, rec.tracks, rec.orientation, rec.score, rp,
                       axis=again.fit.axis, centre=again.fit.p0, radius=again.fit.radius)
    if not again.ok:
        return rec
    # the same surface better seen, not another one the gaps' points drew the fit to
    _, rho, _ = axial_radial(xyz[rec.points[fit.inliers]], again.fit, angles=False)
    share = float(np.mean(np.abs(rho - again.fit.radius) <= rp.fit.inlier_threshold(again.fit.radius)))
    if share < rp.refit_keep_inliers or again.fit.radius > rp.refit_max_growth * fit.radius:
        return rec
    # where the gaps confirm the slabs' circle, the slabs' fit stands: the gaps' points add a
    # rack's supports and neighbours to it, off which its pieces at a flange were refused
    # (medium plant 12 at 0 %: a 0.08 m rack pipe refitted at 0.081 m, its pieces then at 0.081 m
    # out of round and at 0.104 m)
    return again if abs(again.fit.radius - fit.radius) > rp.refit_min_change * fit.radius else rec


def _wider_than_boxes(rec: Recovered, track: Track, m: SliceMapping, rp: RecoveryParams) -> str:
    """Why ``rec``'s fit is wider than ``track``'s boxes allow ("" when it is not): several objects."""
    px = m.pixel
    widest = float(np.minimum(track.boxes[:, 2], track.boxes[:, 3]).max()) * px
    if track.variant and rp.variant_span and orientation_of(rec.fit.axis, m.axis) == "variant":
        # its boxes are chords of a cylinder lying across the slices: the frames it was seen in span it too
        widest = max(widest, int(np.count_nonzero(track.online)) * m.interval)
    if rec.fit.radius > rp.max_radius_over_box * widest / 2 + 2 * px:
        return f"radius {rec.fit.radius:.3f} m wider than its boxes ({widest:.3f} m across): several objects"
    return ""


def _only_short(rec: Recovered, xyz: np.ndarray, rp: RecoveryParams) -> bool:
    """Whether ``rec`` failed only for being shorter than ``min_length_over_radius`` radii (it is
    ``min_length`` long at least, and its fit passes every other shape test)."""
    fit = rec.fit
    if (fit is None or not fit.ok or fit.length < rp.min_length
            or fit.length >= rp.min_length_over_radius * fit.radius):
        return False
    pts = gather64(xyz, rec.points)
    return not shape_failure(fit, pts, rp, check_length=False)


#: beyond 60 degrees from the slicing axis (this cosine) the slabs cut a run along its length: its
#: frames do not step along it (:func:`extend_run`), and its flanges are looked for in the gaps
#: beside its frames (:func:`_between`)
_ACROSS_COS = 0.5


def _flanges(fit: CylinderFit, pts: np.ndarray, rp: RecoveryParams) -> np.ndarray:
    """:func:`.flange_breaks` of a fit's run with the rules ``rp`` asks for."""
    return flange_breaks(fit, pts, must_end=rp.flange_must_end, surface_rms=fit.rms if rp.flange_thickness else None,
                         not_flat=rp.flange_not_flat, not_collar=rp.flange_not_collar)


def _run_flanges(fit: CylinderFit, track: Track, frame_points: FramePoints, rp: RecoveryParams, *,
                 radius: float | None = None) -> np.ndarray:
    """(k, 3) the flanges on ``fit``'s axis among the points of ``track``'s whole run
    (:func:`_ring_points`), the rings measured from ``radius`` (the fit's own when None): those a
    later fit of the run keeps (``known`` of :func:`_split`). (Those among all the points around a
    run across the slicing axis, :func:`_across_flanges`, are read from the last fit of the run,
    whatever was trimmed or refitted before.)"""
    wide = _ring_points(fit, track, frame_points, rp)
    at = fit if radius is None else replace(fit, radius=radius)
    brk = _flanges(at, gather64(frame_points.xyz, wide), rp)
    return fit.p0 + brk[:, None] * fit.axis


def _ring_points(fit: CylinderFit, track: Track, frame_points: FramePoints, rp: RecoveryParams, *,
                 followed: np.ndarray | None = None) -> np.ndarray:
    """The points a run's flanges are looked for among, increasing: ``track``'s boxes grown by
    their size, ``followed`` (those around the axis in the frames the run was followed into,
    :func:`extend_run`) and the points between the slabs (:func:`_between`)."""
    wide = union_indices(track_points(track, frame_points, margin=rp.margin, grow=1.0),
                         _between(fit, frame_points, rp, track))
    return wide if followed is None or not len(followed) else union_indices(wide, followed)


def _across_flanges(fit: CylinderFit, frame_points: FramePoints, rp: RecoveryParams) -> np.ndarray:
    """(k, 3) the flanges on the axis of a run more than 60 degrees from the slicing axis among
    every point of the slabs and gaps within 2.2 radii + 2 cm of it (:meth:`FramePoints.around`;
    ``rp.flanges_around_across``); none for other runs, for wider ones than
    ``rp.max_flange_pipe_radius`` and when it is off.

    They add to those found among the track's own points (:func:`_ring_points`), not replace them:
    all the points around a flange hold its faces too, the annuli between pipe and rim, which make
    its ring less concentric, and more of the pipe beside it (medium plant 12: an 8 cm rack pipe's
    flange, found among its track's points, was not among all of them, at 0, 3, 5 and 10 % noise).
    A tee's collar all round its pipe is among them too: the rings are read with the collar rule
    (``flange_not_collar``; medium plant 27 at 3 %: a 0.15 m rack pipe was cut at its tee without).
    """
    if (not rp.flanges_around_across or fit.radius > rp.max_flange_pipe_radius
            or abs(float(fit.axis @ frame_points.mapping.axis)) >= _ACROSS_COS):
        return np.zeros((0, 3))
    idx = frame_points.around(fit, reach=2.2 * fit.radius + 0.02)
    brk = _flanges(fit, gather64(frame_points.xyz, idx), replace(rp, flange_not_collar=True))
    return fit.p0 + brk[:, None] * fit.axis


def _between(fit: CylinderFit, frame_points: FramePoints, rp: RecoveryParams, track: Track | None = None
             ) -> np.ndarray:
    """The points between the slabs where a flange of ``fit``'s pipe would be: around its axis for a
    run within 30 degrees of the slicing axis (:meth:`FramePoints.along`); for one more than 60
    degrees from it, in the track's boxes grown as for its own points, in the gaps beside its frames
    (:meth:`FramePoints.gaps_of`); else none."""
    if not rp.flanges_between_slabs or fit.radius > rp.max_flange_pipe_radius or frame_points.between is None:
        return np.zeros(0, np.int64)
    if abs(float(fit.axis @ frame_points.mapping.axis)) >= _ACROSS_COS:
        # flange_breaks reads rings out to 2.2 radii + 1 cm; ``along`` gives none past 30 degrees
        # (30-60 degrees: the slabs cross the pipe's whole section at a slant, and see its flange's
        # ring about as they see the pipe; with the gaps' points, a 45-degree pipe's flange at 10 %
        # noise on medium plant 12 was seen in 6 sectors of the pipe's 9, one too few)
        return frame_points.along(fit, reach=2.2 * fit.radius + 0.02)
    if track is None or not rp.flanges_across_gaps:
        return np.zeros(0, np.int64)
    return frame_points.gaps_of(track, margin=rp.margin, grow=1.0)


def extend_run(rec: Recovered, frames: np.ndarray, frame_points: FramePoints,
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
    frame_points : FramePoints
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
    if cos < _ACROSS_COS or not len(frames):
        return rec, none
    xyz = frame_points.xyz
    inl = gather64(xyz, rec.points[fit.inliers])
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
            col0, row0 = axis_pixel(fit, m, float(m.frame_c(k)))
            cand = frame_points.near(k, col0, row0, reach_px)
            _, rho, ang_k = axial_radial(xyz[cand], fit)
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
    idx = union_indices(rec.points, np.concatenate(added))
    longer = fit_points(idx, xyz, rec.tracks, rec.orientation, rec.score, rp, axis=a, centre=fit.p0, radius=r)
    if longer.ok and longer.fit.length > fit.length and longer.fit.rms <= 1.5 * fit.rms + 0.002:
        return longer, unique_indices(np.concatenate(near))
    return rec, none


def trimmed_track(track: Track, head: int, tail: int) -> Track:
    """``track`` without its first ``head`` and last ``tail`` frames."""
    sl = slice(head, len(track.frames) - tail)
    return replace(track, frames=track.frames[sl], boxes=track.boxes[sl], scores=track.scores[sl],
                   online=track.online[sl])


#: points from which a fit first gives the heap's free pages back (a few milliseconds, beside seconds)
TRIM_POINTS = 100_000


def fit_points(idx: np.ndarray, xyz: np.ndarray, key, orientation: str, score: float, rp: RecoveryParams, *,
         axis=None, centre=None, radius=None) -> Recovered:
    """Fit the points ``xyz[idx]`` (from ``axis``, ``centre``, ``radius`` when given) and judge the
    fit's shape (:func:`shape_failure`); one object of several is kept (``rp.one_object``)."""
    if len(idx) < rp.min_points:
        return Recovered(key, None, idx, f"{len(idx)} points (fewer than {rp.min_points})", orientation, score)
    if len(idx) >= TRIM_POINTS:
        # the pages the last fits freed go back before this one takes its own: unreturned, the holes
        # they leave stay resident beside new pages (medium plant 12 at 3 %: a join of the floor's
        # strips, 828 000 points, fitted from four starts)
        trim_heap()
    # each fit centres its own gathered copy in place (one copy of up to 800 000 points fewer)
    fit = fit_cylinder(gather64(xyz, idx), axis=axis, centre=centre, radius=radius, params=rp.fit,
                       overwrite_points=True)
    if not fit.ok and axis is not None:        # a bad start: the fit's own initial guess
        fit = fit_cylinder(gather64(xyz, idx), params=rp.fit, overwrite_points=True)
    if not fit.ok:
        return Recovered(key, fit, idx, f"fit failed: {fit.reason}", orientation, score)
    pts = gather64(xyz, idx)
    fit = _other_side(fit, pts, rp)
    if rp.one_object:
        single = _one_object(fit, pts, rp)
        if single is not None:
            fit, sel = single
            idx, pts = idx[sel], pts[sel]
    fit = without_stray_ends(fit, pts, rp)
    return Recovered(key, fit, idx, shape_failure(fit, pts, rp), orientation, score)


def without_stray_ends(fit: CylinderFit, pts: np.ndarray, params: RecoveryParams | None = None) -> CylinderFit:
    """``fit`` with the stray groups of inliers at its ends left out, and its ends at the rest.

    A fit's ends are its inliers' extent along the axis, and any points that happen to lie on its
    surface, however far along, count: on medium plant 12 (3 % noise) a 0.125 m pipe's fit held its
    pipe and its elbow over 1.6 m, then, 1.4 m further along the axis, 152 points of a wall, and came
    out 3.55 m long against the pipe's 1.23 m. The inliers are cut into groups where ``stray_gap`` m
    (or two radii, when more) along the axis hold none, and a group at an end holding under
    ``stray_share`` of them is left out, then the next, while more than one group is left.

    Parameters
    ----------
    fit : CylinderFit
        A successful fit of ``pts``.
    pts : (n, 3) float64
        The points it was fitted on (``fit.inliers`` indexes them).
    params : RecoveryParams, optional

    Returns
    -------
    CylinderFit
        ``fit`` itself when nothing is left out; else its ends, inliers, their count and rms
        are those of the groups kept.
    """
    rp = params or RecoveryParams()
    if rp.stray_share <= 0 or not fit.ok:
        return fit
    inl = np.flatnonzero(fit.inliers)
    t, rho, _ = axial_radial(pts[inl], fit, angles=False)
    ts = np.sort(t)
    cuts = np.flatnonzero(np.diff(ts) > max(rp.stray_gap, 2.0 * fit.radius))
    if not len(cuts):
        return fit
    bounds = np.r_[0, cuts + 1, len(ts)]
    counts = np.diff(bounds)
    lo, hi = 0, len(counts)                        # the groups kept: [lo, hi)
    while hi - lo > 1 and counts[lo] < rp.stray_share * len(ts):
        lo += 1
    while hi - lo > 1 and counts[hi - 1] < rp.stray_share * len(ts):
        hi -= 1
    if lo == 0 and hi == len(counts):
        return fit
    t0, t1 = ts[bounds[lo]], ts[bounds[hi] - 1]
    kept = (t >= t0) & (t <= t1)
    inliers = np.zeros_like(fit.inliers)
    inliers[inl[kept]] = True
    a = fit.axis
    rms = float(np.sqrt(np.mean((rho[kept] - fit.radius) ** 2)))
    return replace(fit, p0=fit.p0 + t0 * a, p1=fit.p0 + t1 * a, inliers=inliers, n_inliers=int(kept.sum()), rms=rms)


def without_heads(fit: CylinderFit, pts: np.ndarray, params: RecoveryParams | None = None, *, rounds: int = 3
                  ) -> tuple[CylinderFit, np.ndarray] | None:
    """``(fit, selection)``: ``fit`` again on the points between its heads (:func:`.head_ends`),
    ``selection`` (n,) bool of ``pts`` those points; None when it has no heads, or when the new
    fit fails or is another cylinder (its radius 10 % off, its axis 5 degrees).

    The points of a head pull the axis and widen the rms, so the fit is redone without them and
    the heads looked for again on the new fit, up to ``rounds`` times (the small plant of seed 21:
    a 0.41 m tank's fit, 1.6 degrees off level with an rms of 0.038 radii with its heads, is level
    within 0.1 degree at 0.018 radii without them).

    Parameters
    ----------
    fit : CylinderFit
        A successful fit of ``pts``.
    pts : (n, 3) float64
    params : RecoveryParams, optional
        ``head_drop`` (0: off) is :func:`.head_ends`' ``min_drop``.
    rounds : int
    """
    rp = params or RecoveryParams()
    if rp.head_drop <= 0 or not fit.ok:
        return None
    sel = np.ones(len(pts), dtype=bool)
    cur = fit
    for _ in range(rounds):
        t0, t1 = head_ends(cur, pts[sel], min_drop=rp.head_drop)
        if t0 <= 0 and t1 >= cur.length:
            break
        t = axial_radial(pts, cur, angles=False)[0]
        keep = sel & (t >= t0) & (t <= t1)
        if keep.sum() < rp.min_points:
            return None
        again = fit_cylinder(pts[keep], axis=cur.axis, centre=cur.p0 + t0 * cur.axis, radius=cur.radius,
                             params=rp.fit)
        if (not again.ok or abs(again.radius - fit.radius) > 0.1 * fit.radius
                or abs(float(again.axis @ fit.axis)) < np.cos(np.radians(5.0))):
            return None
        sel, cur = keep, again
    if cur is fit:
        return None
    return cur, sel


def shape_failure(fit: CylinderFit, pts: np.ndarray, params: RecoveryParams | None = None, *,
                  check_length: bool = True) -> str:
    """Why a fit is not a cylinder ("" when nothing speaks against it): too few inliers, too wide or
    too thin, too short, too noisy, flat (a plane fits its inliers nearly as well) or tapering.

    Parameters
    ----------
    fit : CylinderFit
        A successful fit of ``pts``.
    pts : (n, 3) float64
        The points it was fitted on (``fit.inliers`` indexes them).
    params : RecoveryParams, optional
    check_length : bool
        False leaves the length out (whether a short run would stand if it were longer).
    """
    rp = params or RecoveryParams()
    if fit.n_inliers < rp.min_points:
        return f"{fit.n_inliers} inliers (fewer than {rp.min_points})"
    if fit.radius > rp.max_radius:
        return f"radius {fit.radius:.3f} m above {rp.max_radius} m"
    if fit.radius < rp.min_radius:
        return f"radius {fit.radius:.4f} m under {rp.min_radius} m: a line of points, not a pipe"
    if check_length and fit.length < max(rp.min_length_over_radius * fit.radius, rp.min_length):
        return f"length {fit.length:.3f} m under {rp.min_length} m or {rp.min_length_over_radius} radii"
    if fit.rms > rp.max_rms_fraction * fit.radius + 0.005:
        return f"rms {fit.rms:.4f} m: not a cylinder"
    arc, flat = arc_and_flatness(fit, pts[fit.inliers])
    if flat < rp.max_flat_any_arc or (arc < rp.min_arc_deg and flat < rp.min_flatness
                                      and not _round_with_margin(fit, pts, rp)):
        return (f"a {arc:.0f} degree arc that a plane fits nearly as well (plane / cylinder rms "
                f"{flat:.1f}): flat, not a cylinder")
    change = radius_change(fit, pts, band=rp.radius_change_band)
    if change > rp.max_radius_change * fit.radius + 0.002:
        return f"radius changes by {change:.3f} m along the axis: not a cylinder (a sphere, a cone)"
    return ""


def roundness(fit: CylinderFit, pts: np.ndarray, rp: RecoveryParams) -> tuple[float, float]:
    """``(departure, bar)``: how far ``fit``'s surface departs from its circle (:func:`.out_of_round`
    of ``pts``, (n, 3), m) and the most it may (``rp.max_out_of_round`` radii plus
    ``rp.out_of_round_noise`` times the noise); both 0 when too few sectors hold points to tell."""
    departure, noise = out_of_round(fit, pts)
    return departure, rp.max_out_of_round * fit.radius + rp.out_of_round_noise * noise


def _round_with_margin(fit: CylinderFit, pts: np.ndarray, rp: RecoveryParams) -> bool:
    """Whether ``fit``'s surface departs from its circle by at most ``rp.narrow_arc_round`` of the
    roundness bar (:func:`roundness`; never when that share is 0 or there is too little to tell)."""
    if rp.narrow_arc_round <= 0:
        return False
    departure, bar = roundness(fit, pts, rp)
    if departure == 0.0 and bar == 0.0:              # too few sectors to tell
        return False
    return departure <= rp.narrow_arc_round * bar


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
    _, rho, _ = axial_radial(pts, fit, angles=False)
    return int((np.abs(rho - fit.radius) <= params.inlier_threshold(fit.radius)).sum())


def _one_object(fit: CylinderFit, pts: np.ndarray, rp: RecoveryParams) -> tuple[CylinderFit, np.ndarray] | None:
    """A fit again on one pipe when its inliers lie on the arcs of two pipes side by side.

    In a pipe rack a circle can pass through the arcs of two neighbouring pipes with as many
    inliers as either pipe's own circle. The inliers are clustered across the axis
    (:func:`.arc_clusters`). When the two largest clusters
    each hold at least ``min_cluster_share`` of them and each is fitted by a circle of its own
    (rms under 15 % of its radius), the larger cluster's not much larger than the fit's (under
    ``max_part_radius`` of it: a short arc fixes its own circle loosely), and those two circles are
    disjoint (two pipes cannot overlap; the arcs of one vessel seen from two sides give overlapping
    circles, however badly a short arc fixes its radius), the points nearer the larger cluster's
    circle than the other's are fitted again (then the other's, when that fit fails).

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
    (k, 3) points found before the run's ends were trimmed) and fit each piece again; the rings
    found are checked again from the pieces' radius when it differs (``flanges_at_piece_radius``)."""
    fit = rec.fit
    if fit.radius > rp.max_flange_pipe_radius:
        return [rec]
    wide_pts = gather64(xyz, wide)
    brk = _flanges(fit, wide_pts, rp)
    found = brk
    if known is not None and len(known):
        t = (np.asarray(known, float) - fit.p0) @ fit.axis
        new = np.all(np.abs(t[:, None] - brk[None, :]) > 0.05, axis=1)      # all True when brk is empty
        brk = np.unique(np.r_[brk, t[new]])
    pieces = cut_at_flanges(rec, brk, xyz, rp)
    if not rp.flanges_at_piece_radius or len(pieces) < 2 or not len(found):
        return pieces
    # the rings were measured from the whole run's radius; its pieces', each fitted on one pipe, may
    # differ (medium plant 28 at 3 %: a 0.125 m pipe fitted at 0.114 m through the elbow at its end,
    # where the collar of its tee, 1.14 of the pipe's radius, stood at 1.25 of the fit's): a ring
    # that is no flange at the pieces' radius, by the collar rule too, does not cut the run
    r = float(np.median([p.fit.radius for p in pieces]))
    if abs(r - fit.radius) <= 0.03 * fit.radius:
        return pieces
    again = _flanges(replace(fit, radius=r), wide_pts, replace(rp, flange_not_collar=True))
    lost = np.array([not np.any(np.abs(again - b) <= 0.05) for b in found], dtype=bool)
    if not lost.any():
        return pieces
    kept = np.setdiff1d(brk, found[lost])
    if len(kept):
        return cut_at_flanges(rec, kept, xyz, rp)
    whole = fit_points(rec.points, xyz, rec.tracks, rec.orientation, rec.score, rp, axis=fit.axis, centre=fit.p0,
                       radius=r)
    return [whole] if whole.ok else [rec]


def cut_at_flanges(rec: Recovered, brk: np.ndarray, xyz: np.ndarray, rp: RecoveryParams, *,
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
    pts = gather64(xyz, rec.points)
    t, _, _ = axial_radial(pts, fit, angles=False)
    edges = np.concatenate([[-np.inf], inner, [np.inf]])
    pieces = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (t >= lo + 0.03) & (t < hi - 0.03)
        part = fit_points(rec.points[sel], xyz, rec.tracks, rec.orientation, rec.score, rp, axis=fit.axis,
                    centre=fit.p0, radius=fit.radius)
        if part.ok and part.fit.length >= rp.min_piece:
            pieces.append(replace(part, breaks=break_points))
    return pieces or ([replace(rec, breaks=break_points)] if keep_whole else [])
