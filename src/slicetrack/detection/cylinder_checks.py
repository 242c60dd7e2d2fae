"""Shape checks of a fitted cylinder against the points it came from (used by the 3D recovery).

* :func:`flange_breaks`: where a concentric wider ring surrounds a pipe run (a flange pair: the
  truth's cylinders end there);
* :func:`radius_change`: how much the distance from the axis changes along it (spheres and cones
  change, cylinders do not);
* :func:`head_ends`: how far a fit's ends reach into the heads closing a vessel or a tank (where
  the surface curves in towards the axis);
* :func:`arc_and_flatness`: the arc the points cover around the axis and how much worse a plane
  fits them (a platform or a beam in a slice can be fitted by a huge cylinder);
* :func:`out_of_round`: how far, beyond the noise, the surface the points were seen on departs from
  the circle (a box, an I-beam or two objects fitted as one cylinder).
"""

from __future__ import annotations

import numba
import numpy as np

from slicetrack.geometry.cylinder_fit import CylinderFit

__all__ = ["axial_radial", "sector_of", "across_axis", "across_frame", "flange_breaks", "interior_share",
           "radius_change", "head_ends", "arc_and_flatness", "arc_clusters", "out_of_round"]


def sector_of(angle: np.ndarray, sectors: int = 12) -> np.ndarray:
    """The sector, ``0 .. sectors - 1``, of each angle around the axis (radians in ``[-pi, pi]``,
    as :func:`axial_radial` gives them), as (n,) int64."""
    return np.floor((np.asarray(angle) + np.pi) / (2 * np.pi) * sectors).astype(np.int64) % sectors


def axial_radial(pts: np.ndarray, fit: CylinderFit, *, angles: bool = True
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Axial position from ``p0``, distance from the axis and angle around it of each point.

    One compiled pass over the points, with no (n, 3) temporaries: the recovery calls it on tracks
    of up to 700 000 points, where the numpy version's intermediates (the points less ``p0``, their
    part across the axis, their products) held 0.5 times the cloud's xyz array at the recovery's
    peak, and was 10 times slower. The values agree with that version's to a few units in the last
    place (its dot products went through BLAS).

    Parameters
    ----------
    pts : (n, 3) float32 or float64
    fit : CylinderFit
    angles : bool
        False leaves the angles out (the arctangent is most of the cost): ``ang`` is then empty.

    Returns
    -------
    t, rho, ang : (n,) float64
        ``ang`` in ``[-pi, pi]`` around the axis from :func:`across_frame`'s first vector (empty
        when ``angles`` is False).
    """
    pts = np.asarray(pts)
    if pts.dtype != np.float32:
        pts = np.asarray(pts, dtype=np.float64)
    pts = pts.reshape(-1, 3)
    a = np.ascontiguousarray(fit.axis, dtype=np.float64)
    e1, e2 = across_frame(fit)
    n = len(pts)
    t, rho = np.empty(n), np.empty(n)
    ang = np.empty(n if angles else 0)
    _axial_radial(pts, np.ascontiguousarray(fit.p0, dtype=np.float64), a, e1, e2, bool(angles), t, rho, ang)
    return t, rho, ang


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _axial_radial(pts, p0, a, e1, e2, angles, t, rho, ang):  # pragma: no cover - compiled
    for i in range(pts.shape[0]):
        q0 = pts[i, 0] - p0[0]
        q1 = pts[i, 1] - p0[1]
        q2 = pts[i, 2] - p0[2]
        ti = q0 * a[0] + q1 * a[1] + q2 * a[2]
        r0 = q0 - ti * a[0]
        r1 = q1 - ti * a[1]
        r2 = q2 - ti * a[2]
        t[i] = ti
        rho[i] = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        if angles:
            ang[i] = np.arctan2(r0 * e2[0] + r1 * e2[1] + r2 * e2[2], r0 * e1[0] + r1 * e1[1] + r2 * e1[2])


def across_frame(fit: CylinderFit) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors across the fit's axis: the frame :func:`axial_radial` measures angles in and
    :func:`across_axis` gives coordinates in."""
    a = fit.axis
    e1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def across_axis(fit: CylinderFit, pts: np.ndarray) -> np.ndarray:
    """(n, 2) the points across the fit's axis, relative to ``fit.p0``, along :func:`across_frame`."""
    e1, e2 = across_frame(fit)
    q = np.asarray(pts, dtype=np.float64) - fit.p0
    return np.stack([q @ e1, q @ e2], axis=1)


def flange_breaks(fit: CylinderFit, pts: np.ndarray, *, bin_size: float = 0.05, min_points: int = 8,
                  min_sectors: int = 4, min_stand: float = 0.017, must_end: bool = False,
                  surface_rms: float | None = None, not_flat: bool = False, not_collar: bool = False
                  ) -> np.ndarray:
    """Axial positions (from ``fit.p0``) where a ring wider than the pipe surrounds it: a flange.

    A bin of ``bin_size`` along the axis holds a break when at least ``min_points`` of ``pts`` lie
    at 1.25-2.2 radii from the axis there, they spread around it (over ``min_sectors`` of 12
    sectors: a neighbouring pipe covers one or two), most of them at one distance from the axis
    (concentric, unlike a beam the pipe rests on), clear of the scatter of the pipe's own surface
    (their median over 4 robust standard deviations of it from the pipe) and on the sides where the
    pipe itself is seen (as many of them as that many points spread evenly would reach), unless
    they are tightly concentric in four sectors or more (95 % of them at one distance, every
    sector agreeing: a slice across a tilted pipe holds one side of its flange's disc).

    The ring's median must also stand ``min_stand`` clear of the pipe's surface. A tee's collar is
    a concentric ring as well, a few millimetres proud of its pipe (the synthesiser's 0.1 r + 5 mm;
    a butt-welded tee's body is the pipe's own diameter), and on pipes of 2-5 cm radius it lies at
    the 1.25 radii rings are looked from; a flange stands out at least 2.5 cm (ANSI class 150: 3.4
    cm on a half-inch pipe). On medium plants 12 (0, 3, 10 % noise) and 777 (3 %) the rings found at
    tees stood 8-13 mm out, those at flanges 21 mm or more; the run cut at a tee was never fused
    across it again (777 at 3 %: three pipes of 2-5 cm radius, each in two pieces, the shorter a
    false detection).

    Parameters
    ----------
    fit : CylinderFit
    pts : (n, 3)
    min_stand : float
        Least distance of a ring's median from the pipe's surface, m.
    must_end : bool
        Every ring must end along the axis as a flange does (:func:`_short_along`), not only the
        tight ones: the surfaces of two parallel pipes as far from the pipe on both sides are a
        concentric "ring" in four sectors or more, and they go on along it.
    surface_rms : float, optional
        The pipe's surface noise (the fit's rms), m. When given, a ring must be thicker along the
        axis than a plane across it would be: the points of a bin spread along the axis by at least
        this much (standard deviation), or by half what points spread evenly over the bin would,
        when that is less (at high noise a plane's points fill the bin). A flange is 4 cm long at
        least, its rim seen over its length; the face of a column the pipe passes, or of a support,
        is a plane across the axis whose points lie within the noise of one axial position (medium
        plant 28 at 3 %: 0.003 m against the fit's 0.0074; its flange bins, 0.005-0.014 m).
    not_flat : bool
        A ring whose points, across the axis, lie closer to a line than to their circle is a flat
        face or a beam's edges, not a flange: a flange seen over 120 degrees is 0.15 of its radius
        off its chord (medium plant 27: an I-beam under a 4 cm rack pipe, 0.0027 m off a line and
        0.0040 m off the circle; the flanges seen there, 1.7-8 times further off a line).

    not_collar : bool
        A ring with fewer points than lie in its bin between the pipe's surface (three robust
        standard deviations of it, 5 mm at least, above it) and the 1.25 radii rings are looked
        from is the tail of something just proud of the pipe: a tee's collar, 1.1 radii + 5 mm in
        the synthesiser, whose noise and branch reach past 1.25 radii (medium plant 28 at 3 %: a
        0.125 m pipe cut at its tee, 153 points at 1.08-1.24 radii, 23 beyond). A flange's ring
        lies beyond that band, its faces mostly too.

    Returns
    -------
    (k,) float64
        Bin centres, increasing.
    """
    r = fit.radius
    t, rho, ang = axial_radial(np.asarray(pts, dtype=np.float64), fit)
    length = fit.length
    wide = (rho >= 1.25 * r) & (rho <= 2.2 * r + 0.01)          # beyond the run's ends too
    ring = wide & (t > -bin_size) & (t < length + bin_size)
    if ring.sum() < min_points:
        return np.zeros(0)
    b = np.floor(t[ring] / bin_size).astype(np.int64)
    s = sector_of(ang[ring])
    rr = rho[ring]
    t_ring = t[ring]
    across_ring = across_axis(fit, np.asarray(pts, dtype=np.float64)[ring]) if not_flat else None
    t_wide = t[wide]
    s_wide = sector_of(ang[wide])
    pipe = np.abs(rho - r) < 0.15 * r
    tp = t[pipe]
    sp = sector_of(ang[pipe])
    # the scatter of the pipe's own surface (robust): at 10 % noise its tail reaches 1.25 radii
    dev = rho[np.abs(rho - r) < 0.5 * r] - r
    noise = 1.4826 * float(np.median(np.abs(dev - np.median(dev)))) if len(dev) >= 10 else 0.0
    proud = (rho >= r + max(3.0 * noise, 0.005)) & (rho < 1.25 * r)
    b_proud = np.floor(t[proud] / bin_size).astype(np.int64) if not_collar else np.zeros(0, np.int64)
    out = []
    for k in np.unique(b):
        m = b == k
        if m.sum() < min_points:
            continue
        sectors = set(np.unique(s[m]).tolist())
        if len(sectors) < min_sectors:
            continue
        # a flange is concentric: most of its points at one distance from the axis, and so in
        # every sector (a flat face at distance d is d / cos(angle) away: its sectors disagree)
        med = float(np.median(rr[m]))
        if med < r + max(4 * noise, min_stand):   # the tail of the pipe's own noisy surface; a tee's collar
            continue
        if not_collar and int(np.count_nonzero(b_proud == k)) > int(m.sum()):
            continue                               # the tail of a collar just proud of the pipe
        if surface_rms is not None and float(np.std(t_ring[m])) < min(surface_rms, 0.5 * bin_size / np.sqrt(12)):
            continue                               # a plane across the axis, not a ring with a length
        tol = 0.12 * r + 0.003
        concentric = float(np.mean(np.abs(rr[m] - med) < tol))
        if concentric < 0.6:
            continue
        if not_flat and _flat(across_ring[m], rr[m], med):
            continue
        per_sector = [float(np.median(rr[m][s[m] == k])) for k in sectors if int((s[m] == k).sum()) >= 2]
        agree = sum(abs(v - med) < 0.2 * r + 0.003 for v in per_sector)
        if agree < 3 or agree < 0.6 * len(per_sector):
            continue
        # ... and it surrounds the pipe where the pipe is seen nearby (a beam the pipe rests on
        # covers a few sectors on one side of it): 70 % of the sectors that many points spread
        # evenly over the seen ones would reach (a thin slab holds a dozen points of a flange)
        # A ring that tight in four sectors or more is no beam (a flat face over 120 degrees is
        # twice as far at its edges as at its middle), and a slice crossing a tilted pipe sees a
        # flange's disc on one side only, however much of the pipe around it the other slices see
        centre = (k + 0.5) * bin_size
        near = np.abs(tp - centre) < max(0.3, 3 * r)
        seen = set(np.unique(sp[near]).tolist())
        reach = len(seen) * (1.0 - (1.0 - 1.0 / max(len(seen), 1)) ** int(m.sum()))
        ends = _short_along(t_wide, s_wide, sectors, centre, r, int(m.sum()), bin_size) if must_end else None
        if ends is False:
            continue
        tight = (len(sectors) >= 4 and concentric >= 0.95 and agree == len(per_sector)
                 and (ends or _short_along(t_wide, s_wide, sectors, centre, r, int(m.sum()), bin_size)))
        if seen and len(sectors & seen) < 0.7 * reach and not tight:
            continue
        out.append(centre)
    return np.array(out)


def _flat(across: np.ndarray, rho: np.ndarray, med: float) -> bool:
    """Whether points, (n, 2) across an axis (:func:`across_axis`) at distances ``rho`` from it,
    lie closer (rms) to a line than to the circle of radius ``med``."""
    if len(across) < 3:
        return False
    q = across - across.mean(axis=0)
    line = float(np.sqrt(max(np.linalg.eigvalsh(q.T @ q / len(q))[0], 0.0)))
    return line < float(np.sqrt(np.mean((rho - med) ** 2)))


def _short_along(t_ring: np.ndarray, s_ring: np.ndarray, sectors: set, centre: float, r: float,
                 count: int, bin_size: float) -> bool:
    """Whether a ring at ``centre`` ends along the axis as a flange does: a flange is at most half a
    radius long (4 cm at least), so a bin's length beyond that on either side, its sectors hold under
    a third of its ``count`` ring points. The side of a tee's branch rises from the pipe over twice
    the branch's radius, in the same sectors (medium plant 12's r 0.25 m pipe 103 was cut at both
    edges of its tee's branch at 0 % noise)."""
    d = 0.5 * max(0.04, 0.5 * r) + bin_size
    same = np.isin(s_ring, list(sectors))
    for side in (-1.0, 1.0):
        lo, hi = sorted((centre + side * d, centre + side * (d + bin_size)))
        if int((same & (t_ring >= lo) & (t_ring < hi)).sum()) >= count / 3:
            return False
    return True


def arc_and_flatness(fit: CylinderFit, pts: np.ndarray) -> tuple[float, float]:
    """The arc of the surface the points cover around the axis (degrees, 360 less the widest empty
    sector of 10 degree bins) and how much worse a plane fits them than the cylinder (plane rms
    over cylinder rms: 1-2 for a flat patch fitted by a huge cylinder, tens for a pipe's arc).

    Parameters
    ----------
    fit : CylinderFit
    pts : (n, 3)
        The fit's inliers.
    """
    if len(pts) < 3:
        return 0.0, 0.0
    _, _, ang = axial_radial(pts, fit)
    hit = np.zeros(36, bool)
    hit[sector_of(ang, 36)] = True
    if hit.all():
        arc = 360.0
    else:
        h = np.roll(hit, -int(np.argmax(hit)))            # start on a covered bin
        longest = run = 0
        for v in h[1:]:
            run = 0 if v else run + 1
            longest = max(longest, run)
        arc = 360.0 - 10.0 * longest
    q = pts - pts.mean(axis=0)
    plane_rms = float(np.sqrt(max(np.linalg.eigvalsh(q.T @ q / len(q))[0], 0.0)))
    return arc, plane_rms / max(fit.rms, 1e-9)


def out_of_round(fit: CylinderFit, pts: np.ndarray, *, sectors: int = 16, band: float = 0.5, core: float = 0.8,
                 min_points: int = 10) -> tuple[float, float]:
    """How far the surface departs from the fitted circle in a systematic way, and the noise.

    The points within ``band`` radii of the surface (and within the fit's extent along the axis) are
    binned into ``sectors`` around the axis, and each sector's median distance off the circle is
    its systematic departure: noise averages out of it, a shape does not (a box's face lies inside
    the circle that fits it, its corners outside; an I-beam's flanges and web alike). The departure
    is the rms of those medians, weighted by the sectors' points, over the core of the arc: the
    fullest sectors that together hold ``core`` of the points (a neighbouring pipe or a bracket
    within the band fills a few sparse sectors of its own). The noise is the robust scatter of the
    points about their sector's median.

    Parameters
    ----------
    fit : CylinderFit
    pts : (n, 3)
    sectors, band, core, min_points : int, float, float, int
        Sectors around the axis; half-width of the band, radii; share of the points in the core
        sectors; fewest points a sector is measured on.

    Returns
    -------
    departure, noise : float
        Metres; both 0 when fewer than three sectors hold ``min_points``.
    """
    t, rho, ang = axial_radial(np.asarray(pts, dtype=np.float64), fit)
    r = fit.radius
    m = (np.abs(rho - r) < band * r) & (t >= 0) & (t <= fit.length)
    e = rho[m] - r
    s = sector_of(ang[m], sectors)
    count = np.bincount(s, minlength=sectors)
    measured = count >= min_points
    if measured.sum() < 3:
        return 0.0, 0.0
    order = np.argsort(s, kind="stable")
    es, starts = e[order], np.r_[0, np.cumsum(count)]
    med = np.array([np.median(es[starts[k]:starts[k + 1]]) if measured[k] else 0.0 for k in range(sectors)])
    use = measured[s]
    noise = 1.4826 * float(np.median(np.abs(e[use] - med[s[use]])))
    fullest = np.argsort(-count, kind="stable")
    share = np.cumsum(count[fullest]) / max(int(count.sum()), 1)
    kept = fullest[:int(np.searchsorted(share, core)) + 1]
    kept = kept[measured[kept]]
    departure = float(np.sqrt(np.average(med[kept] ** 2, weights=count[kept])))
    return departure, noise


def two_face_ratio(fit: CylinderFit, pts: np.ndarray) -> tuple[float, float]:
    """How well two straight faces explain a fit's inliers against its circle: the rms distance of
    the inliers, across the axis, from two lines (one through each side of the best of 13 places
    20-80 % of the way along the arc they cover), over their rms distance from the circle; and the
    ratio a true arc as wide would give.

    A circle can pass through a corner of flat faces, such as where an I-beam's web meets its flange
    plate or the two legs of an angle, and the faces' points lie on it within the noise of a pipe's.
    Two lines fit such points better than the circle (ratio under 1). They fit a true arc's worse:
    each half of an arc of angle A departs from its chord's line by ``r (A / 4)^2 / sqrt(45)`` rms,
    which adds to the noise, so a true arc's ratio is ``sqrt(1 + (that / circle rms)^2)``, near 1
    for a narrow arc (60 degrees at 3 % noise: 1.05) and large for a wide one. Over the fits of true
    cylinders on the scenes replayed on 2026-12-22 the ratio was 1.10 or more, for six fits on
    beams and racks 0.82-1.03.

    Parameters
    ----------
    fit : CylinderFit
    pts : (n, 3)
        The fit's inliers (a few thousand are plenty).

    Returns
    -------
    (ratio, true_arc) : float, float
        Both ``inf`` for fewer than 6 points or a circle they lie exactly on.
    """
    _, _, ratio, true_arc = two_faces(fit, pts)
    return ratio, true_arc


def two_faces(fit: CylinderFit, pts: np.ndarray) -> tuple[np.ndarray, int, float, float]:
    """:func:`two_face_ratio` with the faces: ``(q, m, ratio, true_arc)``, where ``q`` (n, 2) are
    the points across the axis (:func:`across_axis`) in their order along the arc and the two
    lines are fitted to ``q[:m]`` and ``q[m:]`` (``m`` 0 when there are too few points)."""
    pts = np.asarray(pts, dtype=np.float64)
    none = (np.zeros((0, 2)), 0, float("inf"), float("inf"))
    if len(pts) < 6:
        return none
    _, rho, ang = axial_radial(pts, fit)
    circle = float(np.sqrt(np.mean((rho - fit.radius) ** 2)))
    if circle <= 0:
        return none
    order = np.argsort(ang)
    a = ang[order]
    gaps = np.diff(np.r_[a, a[0] + 2 * np.pi])
    k = int(np.argmax(gaps))                       # the arc starts after its widest gap
    arc = 2 * np.pi - float(gaps[k])
    q = across_axis(fit, pts)[np.r_[order[k + 1:], order[:k + 1]]]
    n = len(q)
    sag = fit.radius * (arc / 4) ** 2 / np.sqrt(45.0)

    def line_ss(x: np.ndarray) -> float:          # sum of squared distances from the best line
        c = x - x.mean(axis=0)
        return float(max(np.linalg.eigvalsh(c.T @ c)[0], 0.0))

    best, m = min((line_ss(q[:m]) + line_ss(q[m:]), m) for m in (int(f * n) for f in np.linspace(0.2, 0.8, 13)))
    return q, m, float(np.sqrt(best / n)) / circle, float(np.sqrt(1.0 + (sag / circle) ** 2))


def interior_share(fit: CylinderFit, pts: np.ndarray, *, depth: float = 0.4, end_margin: float = 2.0) -> float:
    """Points deep inside the fitted circle, per inlier of the fit.

    A scanner sees a pipe's outer surface only: nothing lies inside it but noise and the odd mixed
    pixel. A circle fitted across the noisy band of a plate (an I-beam's flange at 10 % noise), or
    through the arcs of two pipes of a rack, holds points deep inside. Counted are the points more
    than ``depth`` radii inside the surface (nearer the axis than ``(1 - depth) r``) and more than
    ``end_margin`` radii (at most a quarter of the length) inside the fit's ends, where an elbow's
    bend enters the cylinder's continuation.

    Parameters
    ----------
    fit : CylinderFit
    pts : (n, 3)
        The points the fit was made on (its tracks' boxes).
    depth, end_margin : float
        In radii.

    Returns
    -------
    float
        Their count over ``fit.n_inliers`` (0 when it has none).
    """
    t, rho, _ = axial_radial(np.asarray(pts, dtype=np.float64), fit, angles=False)
    r = fit.radius
    margin = min(end_margin * r, 0.25 * fit.length)
    deep = (rho < (1.0 - depth) * r) & (t >= margin) & (t <= fit.length - margin)
    return float(deep.sum()) / fit.n_inliers if fit.n_inliers else 0.0


def radius_change(fit: CylinderFit, pts: np.ndarray, *, band: float = 0.5) -> float:
    """How much the distance of the surface from the axis changes along it: the largest difference
    between the median distance in the middle third of the fit's extent and in either end third,
    over the points within ``band`` radii of the surface (0 for a cylinder, ~0.15 r for the band of a
    sphere that a cylinder fits best).

    Parameters
    ----------
    fit : CylinderFit
    pts : (n, 3)
    band : float
        Radii; a wide band takes in the points of supports and neighbours beside the pipe.
    """
    t, rho, _ = axial_radial(np.asarray(pts, dtype=np.float64), fit, angles=False)
    r, length = fit.radius, fit.length
    near = np.abs(rho - r) < band * r
    thirds = [near & (t >= k * length / 3) & (t < (k + 1) * length / 3) for k in range(3)]
    if min(int(m.sum()) for m in thirds) < 5:
        return 0.0
    med = [float(np.median(rho[m])) for m in thirds]
    return max(abs(med[0] - med[1]), abs(med[2] - med[1]))


def head_ends(fit: CylinderFit, pts: np.ndarray, *, min_drop: float = 0.03, band: float = 0.5,
              depth: float = 1.2, min_points: int = 8) -> tuple[float, float]:
    """``(t0, t1)``: the part of the fit's extent ``[0, length]`` (m along the axis from ``p0``) left
    when the heads closing it are cut off, ``(0, length)`` when there are none.

    A vessel's or a tank's head curves in from the shell towards the axis, and the fit's inliers
    reach into its first part, where the surface is still within the inlier band: on the small
    plant of seed 21 a 0.41 m tank's fit ran 0.19 and 0.25 m past its shell into the heads, whose
    points (over a quarter of them, where a head faced a scanner) tilted the axis 1.6 degrees and
    doubled the rms (0.038 radii, three times the scene's median; 0.018 without them). The points
    within ``band`` radii of the surface and within ``depth`` radii of an end (a hemispherical head
    is one radius deep) are binned along the axis (bins of ``max(0.05 m, r / 8)``); walking in from
    each end, a bin whose median distance from the axis is short of the radius by more than
    ``min_drop`` radii and three standard errors of the median (from the inliers' noise) is head,
    bins under ``min_points`` points are passed over, and the first other bin ends the walk.

    Parameters
    ----------
    fit : CylinderFit
        A successful fit of ``pts``.
    pts : (n, 3) float64
        The points it was fitted on (``fit.inliers`` indexes them).
    min_drop, band, depth : float
        Radii.
    min_points : int

    Returns
    -------
    (float, float)
    """
    r, length = float(fit.radius), float(fit.length)
    t, rho, _ = axial_radial(np.asarray(pts, dtype=np.float64), fit, angles=False)
    inl = np.asarray(fit.inliers, dtype=bool)
    if not inl.any() or not length > 0:
        return 0.0, length
    sigma = 1.4826 * float(np.median(np.abs(rho[inl] - r)))
    size = max(0.05, r / 8)
    reach = min(depth * r, length / 3)
    near = np.abs(rho - r) < band * r

    def cut(s: np.ndarray) -> float:            # s: distance in from the end, of the band's points
        m = near & (s >= 0) & (s < reach)
        if not m.any():
            return 0.0
        k = np.floor(s[m] / size).astype(np.int64)
        order = np.lexsort((rho[m], k))
        ks, rs = k[order], rho[m][order]
        starts = np.flatnonzero(np.r_[True, np.diff(ks) > 0])
        counts = np.diff(np.r_[starts, len(ks)])
        depth_cut = 0.0
        for b, st, n in zip(ks[starts], starts, counts):
            if n < min_points:
                continue
            median = 0.5 * (rs[st + (n - 1) // 2] + rs[st + n // 2])
            if r - median <= max(min_drop * r, 3.0 * 1.2533 * sigma / np.sqrt(n)):
                break
            depth_cut = min(float(b + 1) * size, reach)
        return depth_cut

    return cut(t), length - cut(length - t)


def arc_clusters(fit: CylinderFit, pts: np.ndarray, *, cell_fraction: float = 0.2, min_cell: float = 0.01
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The separate clusters of points in the cross-section across the fit's axis.

    Points are projected on the plane across the axis and gridded at ``cell_fraction`` of the
    radius (at least ``min_cell`` m); 8-connected occupied cells form one cluster. One pipe's arc
    is one cluster (two, on the same circle, when two scanners saw opposite sides); a circle through
    the arcs of two neighbouring pipes, or a pipe and a beam, has its points in clusters that do not
    lie on one circle.

    Parameters
    ----------
    fit : CylinderFit
    pts : (n, 3)

    Returns
    -------
    labels : (n,) int64
        Cluster of each point, 0 the largest, then by decreasing size.
    xy : (n, 2) float64
        The points across the axis, relative to ``fit.p0``.
    """
    from scipy import ndimage

    xy = across_axis(fit, pts)
    if not len(xy):
        return np.zeros(0, np.int64), xy
    cell = max(cell_fraction * fit.radius, min_cell)
    ij = np.floor((xy - xy.min(axis=0)) / cell).astype(np.int64)
    grid = np.zeros(tuple(ij.max(axis=0) + 1), bool)
    grid[ij[:, 0], ij[:, 1]] = True
    lab, n = ndimage.label(grid, structure=np.ones((3, 3), bool))
    raw = lab[ij[:, 0], ij[:, 1]] - 1
    sizes = np.bincount(raw, minlength=n)
    rank = np.empty(n, np.int64)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(n)
    return rank[raw], xy
