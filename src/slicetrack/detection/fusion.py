"""Fragments of one cylinder fused (:func:`fuse`): two fits with axes within 5 degrees, radii within
the matching tolerance, each axis within reach of the other's end points and a gap along the axis of
at most ``max_gap``, no flange between them, are fitted again as one. Runs are first cut at the
flanges the fits on their line found (:func:`cut_at_shared_flanges`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from slicetrack.detection.recovered import Recovered, RecoveryParams
from slicetrack.detection.track_fit import cut_at_flanges, fit_points, union_indices

__all__ = ["cut_at_shared_flanges", "fuse"]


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
    merged = fit_points(idx, xyz, a.tracks + b.tracks, big.orientation, (a.score + b.score) / 2, rp,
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
    fitted again as :func:`._split` does, and keep every flange they were cut at. A fit none of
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
        pieces = cut_at_flanges(r, brk, xyz, rp, keep_whole=False)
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
                merged = (_merge(a, b, union_indices(a.points, b.points), xyz, rp)
                          or _merge(a, b, union_indices(a.points[a.fit.inliers], b.points[b.fit.inliers]), xyz, rp))
                if merged is not None:
                    items[i] = replace(merged, breaks=np.concatenate([a.breaks, b.breaks]))
                    del items[j]
                    changed = True
                    break
            if changed:
                break
    return items
