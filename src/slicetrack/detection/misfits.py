"""The scene-wide checks of the fused fits (:func:`refuse_misfits`): an rms far above the scene's,
a surface that is not round (unless the run's straight part is: it went on into a bend), a circle
that holds points deep inside, a second fit of one object, a fit whose points are another's."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from slicetrack.detection.cylinder_checks import axial_radial, interior_share, two_face_ratio
from slicetrack.detection.gathered import gather64
from slicetrack.detection.recovered import Recovered, RecoveryParams
from slicetrack.detection.track_fit import fit_points, roundness, shape_failure, without_heads
from slicetrack.geometry.cylinder_fit import CylinderFit
from slicetrack.geometry.orientation import axis_angle_deg

__all__ = ["reject_rms_outliers", "reject_out_of_round", "reject_filled", "reject_two_faces",
           "reject_coaxial_duplicates", "reject_shared_support", "refuse_misfits"]


#: most inliers of a fit that :func:`reject_two_faces` and :func:`reject_shared_support` read (a
#: seeded sample beyond): enough to measure a shape or a share
SAMPLE = 5000


def _inlier_sample(r: Recovered, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``r``'s inliers, at most :data:`SAMPLE` of them drawn by ``rng``, increasing."""
    idx = r.points[r.fit.inliers]
    if len(idx) > SAMPLE:
        idx = np.sort(rng.choice(idx, SAMPLE, replace=False))
    return idx


def reject_rms_outliers(recovered: list[Recovered], params: RecoveryParams | None = None, *,
                        xyz: np.ndarray | None = None) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: fits whose rms is far above the scene's own (a box edge or a rail fitted
    as a thin cylinder, a cylinder through several objects).

    Noise differs from scan to scan, so the bar is the median of rms / radius over the fitted
    cylinders (most of them pipes), times ``rms_outlier_factor`` but at least ``rms_outlier_floor``,
    plus 0.5 mm; with fewer than 5 fits nothing is refused.

    With ``xyz`` (the cloud the fits' ``points`` index) and ``params.head_drop`` > 0, a refused fit
    is fitted again without the heads closing it (:func:`.without_heads`) and kept when that fit
    passes the shape checks and the bar: a vessel's or a tank's heads curve in from its shell, and
    the inliers in their first part widen the rms and tilt the axis (the small plant of seed 21: a
    0.41 m tank, 0.038 radii with its heads, 0.018 without). Only refused fits are refitted: every
    fit refitted without its heads lost two flanges on medium plant 12 at 10 % and, on plant 27, the
    ends that refuse a 0.88 m circle through a rack's pipes as tapering.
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

    kept, refused = _refuse_where(good, reason)
    if xyz is None or rp.head_drop <= 0:
        return kept, refused
    still = []
    for r in refused:
        pts = gather64(xyz, r.points)
        headless = without_heads(r.fit, pts, rp)
        if headless is not None:
            fit, sel = headless
            again = replace(r, fit=fit, points=r.points[sel], reason=shape_failure(fit, pts[sel], rp))
            if again.ok and not reason(again):
                kept.append(again)
                continue
        still.append(r)
    return kept, still


def _refuse_where(recovered: list[Recovered], reason: Callable[[Recovered], str], *, on: bool = True
                  ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: of the successful fits, those ``reason`` gives no reason against, and the
    others with it; all of them kept when the check is not ``on``."""
    good = [r for r in recovered if r.ok]
    if not on:
        return good, []
    kept, refused = [], []
    for r in good:
        why = reason(r)
        if why:
            refused.append(replace(r, reason=why))
        else:
            kept.append(r)
    return kept, refused


def reject_out_of_round(recovered: list[Recovered], xyz: np.ndarray, params: RecoveryParams | None = None
                        ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: fits whose surface is not round (:func:`.out_of_round` of their points).

    A pump's box fitted as a 0.4 m cylinder, an I-beam column as an 8 cm pipe, a circle through a
    pipe and the beam it rests on: at 5 % noise their points sit 0.05-0.13 radii off the circle in
    the core of the arc, a pipe's under 0.011. The rms cannot tell them apart in noisy scans (the
    inliers' band caps it); the sectors' medians can (noise averages out of them, a shape does not).
    ``max_out_of_round`` <= 0 turns it off. A refused fit stands on its straight part when one
    is round with a margin (:func:`_straight_part`: a run that went on into an elbow).

    Parameters
    ----------
    recovered : list of Recovered
    xyz : (N, 3)
        The cloud the fits' ``points`` index.
    params : RecoveryParams, optional
    """
    rp = params or RecoveryParams()

    def departs(r: Recovered) -> tuple[float, float]:
        return roundness(r.fit, gather64(xyz, r.points), rp)

    def reason(r: Recovered) -> str:
        departure, bar = departs(r)
        if departure <= bar:
            return ""
        return f"out of round: the surface departs {departure * 1000:.1f} mm from the circle, above {bar * 1000:.1f} mm"

    def round_with_margin(r: Recovered) -> bool:
        departure, bar = departs(r)
        return departure <= 0.5 * bar

    kept, refused = _refuse_where(recovered, reason, on=rp.max_out_of_round > 0)
    still = []
    for r in refused:
        shorter = _straight_part(r, xyz, rp, round_with_margin)
        (kept if shorter is not None else still).append(shorter if shorter is not None else r)
    return kept, still


def _straight_part(r: Recovered, xyz: np.ndarray, rp: RecoveryParams, round_: Callable[[Recovered], bool]
                   ) -> Recovered | None:
    """The straight part of a run whose end went on into a bend: ``r`` fitted again without
    ``rp.end_trims`` metres of one end (the shortest trim first), when that fit stands, is
    ``round_``, has the radius within 15 % and an axis that turned back 1-15 degrees; None when no
    trim gives one.

    A run that goes on into an elbow takes the first slices of the bend with it, and its fit tilts to
    hold them (medium plant 12 at 3 % noise: a 0.56 m pipe of r 0.2 m fitted 7 degrees off over 0.59
    m and refused as out of round; without its last 0.1 m it stood upright and round, at 0.29 of
    the bar). Trimming does not make a box or a beam round; where it did at 10 % noise, the fit
    kept its axis (a pipe's circle pulled by clutter: the same 0.2 degrees), changed its radius by
    half (another object) or turned 23-31 degrees. A run whose track went on past its pipe's end
    into another object's points is pulled wide and tilts about a degree (medium plant 28 at 3 %:
    a 0.15 m pipe fitted at 0.17 m over 0.34 m past its end; without the last 0.3 m, at 0.150 m,
    turned 1.1 degrees, 0.06 of the bar): until then the radius had to stay within 10 % and the
    axis turn 2 degrees, and the longest trim was 0.2 m; on ten replayed scenes the wider rule
    changed only that cylinder.
    """
    fit = r.fit
    pts = gather64(xyz, r.points)
    t = (pts - fit.p0) @ fit.axis
    for cut in rp.end_trims:
        if fit.length - cut < max(rp.min_length, rp.min_length_over_radius * fit.radius):
            break
        for keep in (t <= fit.length - cut, t >= cut):
            again = fit_points(r.points[keep], xyz, r.tracks, r.orientation, r.score, rp,
                               axis=fit.axis, centre=fit.p0, radius=fit.radius)
            if not again.ok or abs(again.fit.radius - fit.radius) > 0.15 * fit.radius:
                continue
            turned = float(axis_angle_deg(again.fit.axis, fit.axis))
            if 1.0 <= turned <= 15.0 and round_(again):
                return replace(r, fit=again.fit, points=again.points, reason="")
    return None


def reject_filled(recovered: list[Recovered], xyz: np.ndarray, params: RecoveryParams | None = None
                  ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: fits whose circle holds points deep inside (:func:`.interior_share` of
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

    def reason(r: Recovered) -> str:
        share = interior_share(r.fit, gather64(xyz, r.points))
        if share <= rp.max_interior_share:
            return ""
        return (f"filled: {share:.2f} points per inlier lie 0.4 radii or more inside the circle "
                f"(above {rp.max_interior_share:.2f})")

    return _refuse_where(recovered, reason, on=rp.max_interior_share > 0)


def reject_two_faces(recovered: list[Recovered], xyz: np.ndarray, params: RecoveryParams | None = None
                     ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: fits whose inliers two straight faces explain nearly as well as their
    circle, or better (:func:`.two_face_ratio` under ``max_two_face_ratio``), where a true arc as
    wide would give at least ``two_face_true_arc``: a circle through the corner of a beam, not a
    pipe. (A pipe seen over a narrow arc gives a ratio near 1 and is left to the other checks.)

    On the 13 scenes replayed on 2026-12-22 (medium plants 12 at 0-10 % noise, 777 at 3 and 10 %,
    26-31 at 3 %), 17 of the 38 false detections lay mostly on I-beams; six fits on beams and racks
    had ratios of 0.82-1.03 (the web and flange plate of a beam, the legs of a V), the fits of true
    cylinders 1.10 or more.

    Parameters
    ----------
    recovered : list of Recovered
    xyz : (N, 3)
        The cloud the fits' ``points`` index.
    params : RecoveryParams, optional
    """
    rp = params or RecoveryParams()
    rng = np.random.default_rng(0)

    def reason(r: Recovered) -> str:
        idx = _inlier_sample(r, rng)
        ratio, true_arc = two_face_ratio(r.fit, gather64(xyz, idx))
        if ratio >= rp.max_two_face_ratio or true_arc < rp.two_face_true_arc:
            return ""                              # (a narrow arc: a true one would be near the bar)
        return (f"two straight faces fit its inliers {ratio:.2f} as far off as its circle (under "
                f"{rp.max_two_face_ratio:.2f}): the corner of a beam, not a pipe")

    return _refuse_where(recovered, reason, on=rp.max_two_face_ratio > 0)


def reject_coaxial_duplicates(recovered: list[Recovered], params: RecoveryParams | None = None
                              ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: of fits on one axis that overlap along it, all but the one with the most
    inliers.

    Two fits are on one axis when their axes are within 5 degrees and the shorter's ends lie within
    ``max(r / 2, 0.03)`` (``r`` the larger radius) of the longer's axis; they overlap when they share
    half the shorter's length. A scanner cannot see two such surfaces (one would be inside the
    other), so one of them is a second fit of one object, at the wrong radius: fusion joins only
    fits of one radius. At 10 % noise on medium plant 12, two tracks each held the top and one side
    of a rack pipe of 0.1 m (fitted at 0.096 and 0.078 m, 13 and 17 m long) and two tracks a 6.5 cm
    pipe (0.066 m on 1643 inliers, 0.051 m on 126); no such pair of medium plants 12 (0-10 %) and 777
    (3, 10 %) was two true cylinders.

    Parameters
    ----------
    recovered : list of Recovered
    params : RecoveryParams, optional
    """
    rp = params or RecoveryParams()
    good = [r for r in recovered if r.ok]
    if not rp.coaxial_duplicates:
        return good, []
    order = sorted(range(len(good)), key=lambda i: -good[i].fit.n_inliers)
    winner: dict[int, int] = {}
    for k, i in enumerate(order):
        if i in winner:
            continue
        for j in order[k + 1:]:
            if j not in winner and _coaxial_overlap(good[i].fit, good[j].fit):
                winner[j] = i
    kept = [r for i, r in enumerate(good) if i not in winner]
    refused = [replace(good[j], reason=f"coaxial with a fit of {good[i].fit.n_inliers} inliers (r "
                                       f"{good[i].fit.radius:.3f} m) over half its length or more: one "
                                       f"object found twice") for j, i in sorted(winner.items())]
    return kept, refused


def _coaxial_overlap(a: CylinderFit, b: CylinderFit) -> bool:
    """Whether two fits lie on one axis and share half the shorter's length (see
    :func:`reject_coaxial_duplicates`)."""
    if abs(float(a.axis @ b.axis)) < np.cos(np.radians(5.0)):
        return False
    long_, short_ = (a, b) if a.length >= b.length else (b, a)
    reach = max(max(a.radius, b.radius) / 2, 0.03)
    for p in (short_.p0, short_.p1):
        v = p - long_.p0
        if float(np.linalg.norm(v - (v @ long_.axis) * long_.axis)) > reach:
            return False
    t = sorted([float((short_.p0 - long_.p0) @ long_.axis), float((short_.p1 - long_.p0) @ long_.axis)])
    return min(long_.length, t[1]) - max(0.0, t[0]) >= 0.5 * short_.length


def on_surface(fit: CylinderFit, pts: np.ndarray) -> np.ndarray:
    """(n,) bool: which of ``pts`` (n, 3) lie on the surface of ``fit`` within its length (radial
    distance from its circle at most max(1 cm, 0.1 radii))."""
    t, d, _ = axial_radial(np.asarray(pts, float), fit, angles=False)
    return (np.abs(d - fit.radius) <= max(0.01, 0.1 * fit.radius)) & (t >= 0) & (t <= fit.length)


def reject_shared_support(recovered: list[Recovered], xyz: np.ndarray, params: RecoveryParams | None = None
                          ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: fits whose inliers lie on the surface of a kept fit with more inliers, by
    more than ``max_shared_support`` of them (most inliers first, as for coaxial duplicates); but
    with ``shared_support_mutual``, when the kept fit's inliers lie on the newcomer's surface by as
    much and the newcomer fits its own more closely (rms over radius), the kept fit is refused
    instead, a circle through several objects (what it refused before stays refused).

    A strip box that pairs the side lines of two neighbouring pipes, or a short piece across a pipe,
    is fitted through points another fit already explains, on another axis (coaxial duplicates are
    :func:`reject_coaxial_duplicates`'). On the outputs of medium plants 12 (0-10 % noise) and 777
    (10 %), every true cylinder had at most 0.04 of its points on another's surface; a 0.8 m piece
    across a 0.25 m pipe had 0.56, and two false fits at 10 % 0.81 and 0.21.

    Parameters
    ----------
    recovered : list of Recovered
    xyz : (N, 3) float32
        The cloud the fits' point indices refer to.
    params : RecoveryParams, optional
    """
    rp = params or RecoveryParams()
    good = [r for r in recovered if r.ok]
    if rp.max_shared_support <= 0:
        return good, []
    order = sorted(range(len(good)), key=lambda i: -good[i].fit.n_inliers)
    rng = np.random.default_rng(0)
    kept_idx: list[int] = []
    samples: dict[int, np.ndarray] = {}           # the inliers each fit's check read
    refused = {}
    for i in order:
        r = good[i]
        idx = samples[i] = _inlier_sample(r, rng)
        pts = gather64(xyz, idx)
        best, by = 0.0, None
        for j in kept_idx:
            share = float(on_surface(good[j].fit, pts).mean()) if len(pts) else 0.0
            if share > best:
                best, by = share, j
        if (best > rp.max_shared_support and rp.shared_support_mutual
                and _explains_better(r, good[by], gather64(xyz, samples[by]), rp)):
            o = r.fit
            refused[by] = (f"{best:.2f} of the inliers of a fit of {o.n_inliers} inliers (r "
                           f"{o.radius:.3f} m) lie on its surface, and that fit explains its own inliers "
                           "better: a circle through several objects")
            kept_idx.remove(by)
            kept_idx.append(i)
        elif best > rp.max_shared_support:
            o = good[by].fit
            refused[i] = (f"{best:.2f} of its inliers lie on the surface of a fit of {o.n_inliers} inliers "
                          f"(r {o.radius:.3f} m): points another cylinder explains")
        else:
            kept_idx.append(i)
    kept = [r for i, r in enumerate(good) if i not in refused]
    return kept, [replace(good[i], reason=why) for i, why in sorted(refused.items())]


def _explains_better(r: Recovered, other: Recovered, other_pts: np.ndarray, rp: RecoveryParams) -> bool:
    """Whether ``r``, whose inliers lie on ``other``'s surface, is the better of the two: ``other``'s
    inliers (``other_pts``, (n, 3): the sample its own check read) lie on ``r``'s surface by more than
    ``max_shared_support`` too, and ``r`` fits its own more closely (rms over radius)."""
    back = float(on_surface(r.fit, other_pts).mean()) if len(other_pts) else 0.0
    return back > rp.max_shared_support and r.fit.rms / r.fit.radius < other.fit.rms / other.fit.radius


def refuse_misfits(recovered: list[Recovered], xyz: np.ndarray, params: RecoveryParams | None = None
                   ) -> tuple[list[Recovered], list[Recovered]]:
    """``(kept, refused)``: the scene-wide checks of the fused fits, :func:`reject_rms_outliers`,
    :func:`reject_out_of_round`, :func:`reject_filled`, :func:`reject_two_faces`,
    :func:`reject_coaxial_duplicates` and :func:`reject_shared_support`."""
    kept, refused = reject_rms_outliers(recovered, params, xyz=xyz)
    kept, round_refused = reject_out_of_round(kept, xyz, params)
    kept, filled = reject_filled(kept, xyz, params)
    kept, faces = reject_two_faces(kept, xyz, params)
    kept, twice = reject_coaxial_duplicates(kept, params)
    kept, shared = reject_shared_support(kept, xyz, params)
    return kept, refused + round_refused + filled + faces + twice + shared
