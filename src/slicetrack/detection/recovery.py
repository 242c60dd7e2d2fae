"""3D recovery: every track of a sequence to a cylinder, fused and labelled (:func:`recover_tracks`).

The steps live in their own modules, and their public names are re-exported here:

* :mod:`~slicetrack.detection.recovered`: the options and the results;
* :mod:`~slicetrack.detection.track_fit`: one track's points, its fit and checks, the cuts at flanges;
* :mod:`~slicetrack.detection.strip_join`: strips of one pipe that fail alone, fitted as one;
* :mod:`~slicetrack.detection.fusion`: fragments of one cylinder fused;
* :mod:`~slicetrack.detection.misfits`: the scene-wide checks of the fused fits;
* :mod:`~slicetrack.detection.cylinder_checks`: the shape measures they use.

Here: :func:`recover_sequence` (every track fitted, strips joined), :func:`recover_tracks` (and
fused, checked, labelled), :func:`recover_boxes` (one box list, for the review window) and
:func:`assemble` (fits to cylinders and per-point labels).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from slicetrack.detection.cylinder_checks import arc_and_flatness, flange_breaks, radius_change
from slicetrack.detection.fusion import cut_at_shared_flanges, fuse
from slicetrack.detection.mdp import Track
from slicetrack.detection.misfits import (refuse_misfits, reject_coaxial_duplicates, reject_filled,
                                         reject_out_of_round, reject_rms_outliers)
from slicetrack.detection.recovered import Recovered, RecoveryParams, RecoveryResult
from slicetrack.detection.strip_join import join_failed_strips, split_failed_strips
from slicetrack.detection.track_fit import FramePoints, recover_track, shape_failure, track_points
from slicetrack.errors import ParameterError
from slicetrack.geometry.cylinders import Cylinder
from slicetrack.slicing.mapping import SliceMapping
from slicetrack.slicing.slicer import between_slices

__all__ = ["RecoveryParams", "Recovered", "RecoveryResult", "track_points", "recover_track", "recover_sequence",
           "fuse_and_check", "join_failed_strips", "split_failed_strips", "recover_boxes", "recovered_cylinders",
           "recover_tracks",
           "fuse", "cut_at_shared_flanges", "assemble", "reject_rms_outliers", "reject_out_of_round", "reject_filled",
           "reject_coaxial_duplicates", "refuse_misfits", "shape_failure", "flange_breaks", "radius_change",
           "arc_and_flatness"]


def recover_sequence(tracks: list[Track], xyz: np.ndarray, mapping: SliceMapping, offsets: np.ndarray,
                     indices: np.ndarray, *, params: RecoveryParams | None = None, sequence: str = "",
                     progress: Callable[[str, int, int], None] | None = None,
                     between: tuple[np.ndarray, np.ndarray] | None = None
                     ) -> tuple[list[Recovered], list[Recovered]]:
    """Fit every track of one sequence: ``(cylinders, failures)`` (not yet fused). Variant tracks
    of one pipe, some of which fail alone, are then fitted as one (:func:`join_failed_strips`), and
    those that still fail in two parts (:func:`split_failed_strips`).

    ``between`` is the points between the slabs (``offsets, indices`` of
    :func:`~slicetrack.slicing.slicer.between_slices`), where flanges are looked for too; computed
    here from ``xyz`` when None and ``params.flanges_between_slabs`` asks for them."""
    rp = params or RecoveryParams()
    if between is None and rp.flanges_between_slabs and rp.split_at_flanges:
        between = between_slices(xyz, mapping)
    fp = FramePoints(xyz, mapping, offsets, indices, between=between)
    order = sorted(range(len(tracks)), key=lambda i: int(tracks[i].frames[0]))   # keeps the frame cache warm
    good, bad = [], []
    for k, i in enumerate(order):
        for r in recover_track(tracks[i], fp, params=rp, sequence=sequence):
            (good if r.ok else bad).append(r)
        if progress is not None:
            progress("recovery", k + 1, len(order))
    if rp.join_strips:
        good, bad = join_failed_strips(tracks, good, bad, fp, params=rp, sequence=sequence)
    if rp.split_strips:
        good, bad = split_failed_strips(tracks, good, bad, fp, params=rp, sequence=sequence)
    return good, bad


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
    return recover_track(track, FramePoints(xyz, mapping, offsets, indices), params=rp, sequence=sequence)


def recovered_cylinders(recovered: list[Recovered], origin: np.ndarray) -> list[Cylinder]:
    """The successful items of :func:`recover_boxes` as cylinders in input coordinates (ids 1..)."""
    org = np.asarray(origin, dtype=np.float64)
    out = []
    for r in (r for r in recovered if r.ok):
        f = r.fit
        out.append(Cylinder(id=len(out) + 1, p0=f.p0 + org, p1=f.p1 + org, radius=float(f.radius),
                            orientation=r.orientation, n_points=int(f.n_inliers), score=round(r.score, 6)))
    return out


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


def fuse_and_check(good: list[Recovered], bad: list[Recovered], xyz: np.ndarray, origin: np.ndarray,
                   params: RecoveryParams | None = None
                   ) -> tuple[list[Cylinder], np.ndarray, dict[tuple[str, int], int], list[Recovered]]:
    """The fits of every sequence of a cloud (``good``; ``bad`` their failures) fused (when
    ``params.fuse``), checked scene-wide (:func:`~slicetrack.detection.misfits.refuse_misfits`) and
    assembled (:func:`assemble`): ``(cylinders, labels (N,), track -> cylinder, failures)``, the
    failures with the refused fits after them."""
    rp = params or RecoveryParams()
    if rp.fuse:
        good = fuse(good, rp, xyz=xyz, failures=bad)
    good, refused = refuse_misfits(good, xyz, rp)
    cylinders, labels, cyl_of = assemble(good, origin, len(xyz))
    return cylinders, labels, cyl_of, bad + refused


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
    cylinders, labels, cyl_of, bad = fuse_and_check(good, bad, xyz, origin, rp)
    return RecoveryResult(cylinders, {t: c for (_, t), c in cyl_of.items()}, labels, bad)
