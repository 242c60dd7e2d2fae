"""Strips of one pipe fitted as one: variant tracks that each hold a band of a pipe's surface, and
fail alone, are grouped where their boxes meet and fitted together (:func:`join_failed_strips`);
a variant track that still fails is fitted again in two parts (:func:`split_failed_strips`)."""

from __future__ import annotations

import numpy as np

from slicetrack.detection.mdp import Track
from slicetrack.detection.misfits import reject_out_of_round
from slicetrack.detection.recovered import Recovered, RecoveryParams
from slicetrack.detection.track_fit import FramePoints, recover_track, trimmed_track
from slicetrack.geometry.boxes import iou_matrix

__all__ = ["join_failed_strips", "split_failed_strips"]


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


def _single_results(good: list[Recovered], bad: list[Recovered], sequence: str) -> dict[int, list[Recovered]]:
    """The results of one track each (of ``sequence``), by track id."""
    results: dict[int, list[Recovered]] = {}
    for r in good + bad:
        if len(r.tracks) == 1 and r.tracks[0][0] == sequence:
            results.setdefault(int(r.tracks[0][1]), []).append(r)
    return results


def _without_tracks(rs: list[Recovered], ids: set[int], sequence: str) -> list[Recovered]:
    """``rs`` without the results of one track each whose id (in ``sequence``) is in ``ids``."""
    return [r for r in rs if not (len(r.tracks) == 1 and r.tracks[0][0] == sequence and int(r.tracks[0][1]) in ids)]


def join_failed_strips(tracks: list[Track], good: list[Recovered], bad: list[Recovered],
                       frame_points: FramePoints, *, params: RecoveryParams | None = None,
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
    of two or more with a failed track among them is fitted as one track (:func:`.recover_track`),
    started from the boxes' guess, then from each member's own fit. When every piece of that fit
    stands, and when some members stood alone its inliers hold at least half the inliers of each
    of them (the same surface, not a neighbour the group took in: on medium plant 777 a 0.3 m
    pipe's top band, alone, was fitted as a 0.05 m cylinder) and its rms, in radii, is under 1.5
    times the cleanest one's plus 0.005 (at 1 % noise, medium plant 12, a 0.125 m pipe's clean fit
    of 0.01 radii, joined with a failed track and a noisy 0.048 radii fit beside it, became a fit of
    0.041 radii that the scene's rms bar refused; at 5 % the horizontal tank's bands fitted alone as
    pipes of 0.13 and 0.19 m at 0.06 radii, the tank at 0.043) and it is round
    (:func:`.reject_out_of_round`: at 3 % two 0.08 m pipes on one line, each fitted alone, were
    joined with a failed track beside them into fits the roundness check refused), it replaces the
    members' results.

    Parameters
    ----------
    tracks : list of Track
        The sequence's tracks.
    good, bad : list of Recovered
        What :func:`.recover_track` gave for them: fits and failures.
    frame_points : FramePoints
    params : RecoveryParams, optional
    sequence : str

    Returns
    -------
    (good, bad) : list of Recovered, list of Recovered
        With the groups' fits in place of their members' results.
    """
    rp = params or RecoveryParams()
    results = _single_results(good, bad, sequence)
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
            result = None           # not held while the next start is fitted (a floor's group: 828 000 points)
    if not replaced:
        return good, bad
    return _without_tracks(good, replaced, sequence) + joined, _without_tracks(bad, replaced, sequence)


def split_failed_strips(tracks: list[Track], good: list[Recovered], bad: list[Recovered],
                        frame_points: FramePoints, *, params: RecoveryParams | None = None,
                        sequence: str = "") -> tuple[list[Recovered], list[Recovered]]:
    """Fit again, in two parts, each variant track that failed alone and was not joined.

    The tracker follows a pipe lying across the slices from one frame to the next, and where that
    pipe turns at an elbow, or another object lies beside it in the next slices, the track may go on
    along that one: on medium plant 26 (3 % noise) the track of the 0.4 m pipe 90 held it over
    frames 97-101, then followed its elbow and the 0.125 m pipe beyond over frames 102-110, and the
    fit of all 14 frames (r 2.79 m) was refused as several objects; frames 97-101 alone give the
    pipe, r 0.400 m. A track of four frames or more is cut between the two consecutive frames whose
    boxes overlap least (IoU), each part holding two frames or more, and each part is recovered on
    its own (:func:`.recover_track`, without a further cut). When a part stands, the parts' results
    replace the track's failure; else the failure stays as it was.

    Parameters
    ----------
    tracks : list of Track
        The sequence's tracks.
    good, bad : list of Recovered
        The fits and failures so far (after :func:`join_failed_strips`).
    frame_points : FramePoints
    params : RecoveryParams, optional
    sequence : str

    Returns
    -------
    (good, bad) : list of Recovered, list of Recovered
    """
    rp = params or RecoveryParams()
    results = _single_results(good, bad, sequence)
    redone: dict[int, list[Recovered]] = {}
    for t in tracks:
        rs = results.get(int(t.id))
        n = len(t.frames)
        if not t.variant or n < 4 or not rs or any(r.ok for r in rs):
            continue
        boxes = np.asarray(t.boxes, dtype=np.float64)
        step = np.diag(iou_matrix(boxes[:-1], boxes[1:]))     # frame k - 1 to frame k at k - 1
        cut = 2 + int(np.argmin(step[1:n - 2]))          # the first part holds frames [0, cut)
        parts = [trimmed_track(t, 0, n - cut), trimmed_track(t, cut, 0)]
        out = [r for part in parts for r in recover_track(part, frame_points, params=rp, sequence=sequence)]
        if any(r.ok for r in out):
            redone[int(t.id)] = out
    if not redone:
        return good, bad
    new = [r for rs in redone.values() for r in rs]
    return (_without_tracks(good, set(redone), sequence) + [r for r in new if r.ok],
            _without_tracks(bad, set(redone), sequence) + [r for r in new if not r.ok])
