"""Ring proposals: the circle a large upright cylinder leaves in a slice, found by its geometry.

A vessel, a column or a wide pipe crossing a slice leaves a ring tens to hundreds of pixels across:
a thin arc at low noise, a thick fuzzy annulus at high noise (synthetic noise is a share of the
radius: at 10 % a 0.84 m column's ring is 17 cm thick), often seen on one side only and sparse on
the far one. The cascade's windows learn rings from 1 % noise plants and miss both the largest and
the noisiest; the geometry of a ring is plain whatever its size or noise, so this stage looks for it
directly, beside the cascade:

1. **Components.** The occupied pixels, dilated by ``link`` pixels so a sparse or noisy ring holds
   together, split into connected components; those at least ``min_radius`` across are candidates.
2. **Circles.** In each component, RANSAC on triples of pixels (a fixed seed: the same slice gives
   the same rings) at a tolerance of a share of the radius, then geometric refits (a Huber loss)
   on the pixels in a band whose half-width follows the band's own robust spread (thin at low
   noise, wide at high).
   The inliers of an accepted circle leave the component and the next circle is looked for.
3. **Ellipses** (``max_aspect`` above 1). A pipe tilted from the slicing axis cuts an ellipse (45
   degrees: about 1.45 : 1), which no circle fits; its end fits a circle of about its minor
   half-axis, which holds only part of it. So where no circle is found, or the one found covers
   under three quarters of its angle, RANSAC on 5 pixels (the conic through them; a random stream
   of its own), a geometric refit (a Huber loss on the Sampson distance) and the circle's tests
   below, on the pixels' distances from the ellipse with their angles taken in the frame where
   its major axis is shrunk to its minor one. The ellipse replaces the circle when it holds a
   quarter more pixels, or nearly as many with half the circle's wobble.
4. **Tests.** A circle is a ring when its inliers cover ``min_coverage`` of its angle (an elbow's
   arc spans 90 degrees, a vessel seen from one side 180), its band is thin against its radius,
   its interior is empty (a filled disc or a box's face is no ring), and its arc is dense enough.

A ring's box is the extent of its inlier pixels; its score maps its quality (coverage, emptiness)
onto the cascade's scale above the final threshold, and it joins the cascade's proposals, labelled
invariant, before the last non-maximum suppression.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from slicetrack.detection.components import label_components
from slicetrack.detection.windows import occupancy_integral
from slicetrack.errors import ParameterError
from slicetrack.geometry.trf import huber_circle

__all__ = ["RingParams", "Ring", "RingStage", "find_rings"]

#: an ellipse rounder than this is left to the circle (which was refused there already)
_MIN_ASPECT = 1.15


@dataclass(frozen=True)
class RingParams:
    """How rings are looked for, in metres where a length (converted with the slices' pixel size).

    Parameters
    ----------
    min_radius, max_radius : float
        Radii looked for, m. Below ``min_radius`` the cascade's windows do well.
    link : float
        Dilation joining a sparse or noisy ring into one component, m.
    min_coverage : float
        Share of the circle's angle its inliers must cover.
    sectors : int
        Sectors the angle is counted in (one covered holds two inliers or more).
    max_band : float
        Largest half-width of the inlier band over the radius (10 % noise gives about 0.25).
    max_interior : float
        Occupied pixels well inside the circle, as a share of its inliers, above which it is a disc.
    min_density : float
        Inlier pixels per pixel of covered arc length.
    max_wobble : float
        Largest median over the sectors of their median residual, in bands: a circle forced
        through clutter, two lines or a square misses the points sector by sector.
    min_peak : float
        Least share of the inliers within half the band of the circle.
    hypotheses : int
        RANSAC triples per circle.
    max_points : int
        Pixels a component is subsampled to for RANSAC.
    max_rings : int
        Circles looked for per component.
    max_aspect : float
        Largest ratio of an ellipse's axes looked for (1: circles only; else at least 1.15), where
        no circle is found or the one found covers under three quarters of its angle.
        A cylinder at a tilt t to the slicing axis cuts an ellipse of minor half-axis its radius
        and aspect 1 / cos t, stretched by the slab's thickness (45 degrees: about 1.5).
    seed : int
        Of the RANSAC draws (the same slice gives the same rings).
    """

    min_radius: float = 0.12
    max_radius: float = 4.0
    link: float = 0.02
    min_coverage: float = 0.4
    sectors: int = 36
    max_band: float = 0.3
    max_interior: float = 0.15
    min_density: float = 0.3
    max_wobble: float = 0.15
    min_peak: float = 0.6
    hypotheses: int = 300
    max_points: int = 3000
    max_rings: int = 3
    max_aspect: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 < self.min_radius < self.max_radius:
            raise ParameterError(f"ring radii {self.min_radius}..{self.max_radius}: need 0 < min < max")
        if not 0 < self.min_coverage <= 1 or not 0 < self.max_band < 1:
            raise ParameterError("min_coverage must be in (0, 1] and max_band in (0, 1)")
        if self.max_aspect != 1 and not self.max_aspect >= _MIN_ASPECT:
            raise ParameterError(f"max_aspect {self.max_aspect}: must be 1 (circles only) or at least {_MIN_ASPECT}")
        if self.link < 0 or self.sectors < 8 or self.hypotheses < 1 or self.max_points < 10 or self.max_rings < 1:
            raise ParameterError("link >= 0, sectors >= 8, hypotheses >= 1, max_points >= 10 and "
                                 "max_rings >= 1 are needed")

    def to_json(self) -> dict:
        return dict(self.__dict__)

    @classmethod
    def from_json(cls, doc: dict) -> "RingParams":
        return cls(**doc)


@dataclass(frozen=True)
class Ring:
    """One ring found in a slice (pixel units, image x right and y down; pixel centres at +0.5).

    Attributes
    ----------
    cx, cy, radius : float
    band : float
        Half-width of the inlier band, px.
    coverage : float
        Share of the angle its inliers cover.
    interior : float
        Occupied pixels well inside it over its inliers.
    box : (4,) float64
        MOT box (1-based left, top, width, height) of its inlier pixels.
    quality : float
        0..1, from coverage and emptiness (what its score maps).
    peak : float
        Share of its inliers within half the band.
    density : float
        Inliers per pixel of covered arc length.
    n : int
        Inliers.
    wobble : float
        Median over the sectors of their median residual, in bands.
    aspect : float
        Major over minor axis (1 for a circle). For an ellipse, ``cx, cy`` is its centre,
        ``radius`` its minor half-axis, ``band`` and the residuals behind ``peak`` and ``wobble``
        are its pixels' distances from it (px, Sampson's), and ``coverage`` and ``interior`` are
        measured in the frame where its major axis is shrunk to its minor one.
    angle : float
        Direction of the major axis in [-pi/2, pi/2), radians from the image's x axis towards its y axis.
    """

    cx: float
    cy: float
    radius: float
    band: float
    coverage: float
    interior: float
    box: np.ndarray
    quality: float
    peak: float
    density: float
    n: int
    wobble: float
    aspect: float = 1.0
    angle: float = 0.0


def _circles_through(p: np.ndarray, q: np.ndarray, s: np.ndarray):
    """Centres and radii (k,) of the circles through triples of points (k, 2) each; NaN if collinear."""
    ax, ay = p[:, 0], p[:, 1]
    bx, by = q[:, 0], q[:, 1]
    cx, cy = s[:, 0], s[:, 1]
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    r = np.hypot(ax - ux, ay - uy)
    bad = np.abs(d) < 1e-9
    return np.where(bad, np.nan, ux), np.where(bad, np.nan, uy), np.where(bad, np.nan, r)


def _best_circle(xy: np.ndarray, rng: np.random.Generator, *, r_lo: float, r_hi: float, hypotheses: int,
                 max_points: int) -> tuple[float, float, float] | None:
    """The RANSAC circle of most inliers (tolerance 5 % of its radius, at least 1.5 px) among points (n, 2)."""
    n = len(xy)
    if n < 3:
        return None
    sample = xy if n <= max_points else xy[rng.choice(n, max_points, replace=False)]
    idx = rng.integers(0, len(sample), size=(hypotheses, 3))
    ux, uy, r = _circles_through(sample[idx[:, 0]], sample[idx[:, 1]], sample[idx[:, 2]])
    ok = np.isfinite(r) & (r >= r_lo) & (r <= r_hi)
    if not ok.any():
        return None
    ux, uy, r = ux[ok], uy[ok], r[ok]
    tol = np.maximum(1.5, 0.05 * r)
    best, best_n = -1, 0
    for c in range(0, len(r), 64):                       # (hypotheses, points) a block at a time
        d = np.hypot(sample[None, :, 0] - ux[c:c + 64, None], sample[None, :, 1] - uy[c:c + 64, None])
        cnt = (np.abs(d - r[c:c + 64, None]) <= tol[c:c + 64, None]).sum(axis=1)
        k = int(np.argmax(cnt))
        if cnt[k] > best_n:
            best, best_n = c + k, int(cnt[k])
    if best < 0:
        return None
    return float(ux[best]), float(uy[best]), float(r[best])


def _ellipses_through(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centres, half-axes and major-axis directions (each (k,)) of the conics through 5 points each
    (pts: (k, 5, 2), centred and scaled for conditioning by the caller); NaN where a conic is no
    ellipse."""
    x, y = pts[..., 0], pts[..., 1]
    m = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=-1)          # (k, 5, 6)
    conic = np.linalg.svd(m)[2][:, -1, :]                                          # null vectors
    conic = conic * np.where(conic[:, 0] + conic[:, 2] < 0, -1.0, 1.0)[:, None]      # positive definite
    a, b, c, d, e, f = conic.T
    det = 4 * a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        x0 = (b * e - 2 * c * d) / det
        y0 = (b * d - 2 * a * e) / det
        f0 = a * x0 * x0 + b * x0 * y0 + c * y0 * y0 + d * x0 + e * y0 + f       # the conic at its centre
        mean, half = (a + c) / 2, np.hypot((a - c) / 2, b / 2)
        l_lo, l_hi = mean - half, mean + half                                      # eigenvalues of [[a, b/2], [b/2, c]]
        major, minor = np.sqrt(-f0 / l_lo), np.sqrt(-f0 / l_hi)
    phi = 0.5 * np.arctan2(-b, c - a)                     # direction of the eigenvector of l_lo
    ok = (det > 0) & np.isfinite(major) & np.isfinite(minor) & (minor > 0)
    nan = np.full(len(conic), np.nan)
    return (np.where(ok, x0, nan), np.where(ok, y0, nan), np.where(ok, major, nan), np.where(ok, minor, nan),
            np.where(ok, phi, nan))


def _shrink(xy: np.ndarray, cx: float, cy: float, phi: float, aspect: float) -> np.ndarray:
    """Points (n, 2) in the frame of an ellipse centred at (cx, cy) whose major axis (direction
    ``phi``) is shrunk by ``aspect``: the ellipse becomes a circle of its minor half-axis about 0."""
    c, s = np.cos(phi), np.sin(phi)
    dx, dy = xy[:, 0] - cx, xy[:, 1] - cy
    return np.stack([(c * dx + s * dy) / aspect, -s * dx + c * dy], axis=1)


def _best_ellipse(xy: np.ndarray, rng: np.random.Generator, *, r_lo: float, r_hi: float, max_aspect: float,
                  hypotheses: int, max_points: int,
                  min_inliers: float) -> tuple[float, float, float, float, float] | None:
    """The RANSAC ellipse ``(cx, cy, major, minor, phi)`` of most inliers among points (n, 2), its
    minor half-axis in r_lo..r_hi and its aspect at most ``max_aspect`` (tolerance 5 % of the
    minor half-axis, at least 1.5 px, on the Sampson distance); None when it has fewer than
    ``min_inliers`` inliers per pixel of minor half-axis."""
    n = len(xy)
    if n < 5:
        return None
    sample = xy if n <= max_points else xy[rng.choice(n, max_points, replace=False)]
    centre, scale = sample.mean(axis=0), max(float(sample.std()), 1.0)
    idx = rng.integers(0, len(sample), size=(hypotheses, 5))
    ux, uy, major, minor, phi = _ellipses_through((sample[idx] - centre) / scale)
    ux, uy, major, minor = ux * scale + centre[0], uy * scale + centre[1], major * scale, minor * scale
    ok = np.isfinite(minor) & (minor >= r_lo) & (minor <= r_hi) & (major <= max_aspect * minor)
    if not ok.any():
        return None
    ux, uy, major, minor, phi = ux[ok], uy[ok], major[ok], minor[ok], phi[ok]
    tol = np.maximum(1.5, 0.05 * minor)
    best, best_n = -1, 0
    for c in range(0, len(minor), 64):                   # (hypotheses, points) a block at a time
        sl = slice(c, c + 64)
        d = _ellipse_distance(sample, np.stack([ux[sl], uy[sl], major[sl], minor[sl], phi[sl]]))
        cnt = (np.abs(d) <= tol[sl, None]).sum(axis=1)
        k = int(np.argmax(cnt))
        if cnt[k] > best_n:
            best, best_n = c + k, int(cnt[k])
    # too few inliers for a ring's least arc: no refinement is spent on it
    if best < 0 or best_n * n / len(sample) < min_inliers * minor[best]:
        return None
    return float(ux[best]), float(uy[best]), float(major[best]), float(minor[best]), float(phi[best])


def _ellipse_distance(xy: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Signed Sampson distances, px, of points (n, 2) from the ellipse v (5,) = (cx, cy, major,
    minor, phi), (n,); or from each of h ellipses v (5, h), (h, n): first-order geometric distances
    (within 3 % at 1 px, 13 % at 3 px)."""
    cx, cy, major, minor, phi = (np.asarray(q, float)[..., None] for q in v)
    cs, sn = np.cos(phi), np.sin(phi)
    dx, dy = xy[:, 0] - cx, xy[:, 1] - cy
    u, w = (cs * dx + sn * dy) / major, (-sn * dx + cs * dy) / minor
    return (u * u + w * w - 1) / np.maximum(2 * np.hypot(u / major, w / minor), 1e-12)


def _refine_ellipse(xy: np.ndarray, start: tuple[float, float, float, float, float], rng: np.random.Generator, *,
                    max_points: int) -> tuple[float, float, float, float, float] | None:
    """The ellipse ``(cx, cy, major, minor, phi)`` refitted on the band around ``start`` (Huber
    loss on the Sampson distance, the band following its own robust spread), or None."""
    from scipy.optimize import least_squares

    v = np.asarray(start, float)
    band = max(2.0, 0.3 * v[3])
    for _ in range(2):
        inl = np.flatnonzero(np.abs(_ellipse_distance(xy, v)) <= band)
        if len(inl) < 12:
            return None
        if len(inl) > max_points:
            inl = rng.choice(inl, max_points, replace=False)
        d = _ellipse_distance(xy[inl], v)
        spread = max(1.4826 * float(np.median(np.abs(d - np.median(d)))), 0.5)
        v = least_squares(lambda q: _ellipse_distance(xy[inl], q), v, loss="huber", f_scale=spread,
                          max_nfev=30).x
        v[2:4] = np.abs(v[2:4])                            # the distance does not depend on their signs
        if not (np.all(np.isfinite(v)) and v[3] > 0):
            return None
        d = _ellipse_distance(xy[inl], v)
        band = max(2.0, 2.5 * 1.4826 * float(np.median(np.abs(d - np.median(d)))))
    if v[3] > v[2]:                                         # the axes swapped over in the fit
        v = np.array([v[0], v[1], v[3], v[2], v[4] + np.pi / 2])
    v[4] = (v[4] + np.pi / 2) % np.pi - np.pi / 2
    return tuple(float(q) for q in v)


def _geometric(xy: np.ndarray, start: tuple[float, float, float], scale: float) -> tuple[float, float, float]:
    """Geometric circle (cx, cy, r) of points (n, 2) with a Huber loss at ``scale`` px (trust-region
    steps), from ``start``. The algebraic fit alone is pulled inwards on a short noisy arc, and a
    RANSAC circle on a noisy annulus can be far off: plain Gauss-Newton steps from it run away to a
    line. The fit is SciPy's ``least_squares(method="trf", loss="huber")`` compiled
    (:func:`~slicetrack.geometry.trf.huber_circle`: the same iterates, 4-25x faster)."""
    q = huber_circle(xy, start, f_scale=max(scale, 0.5), max_nfev=50)
    return float(q[0]), float(q[1]), float(abs(q[2]))


def _refine(xy: np.ndarray, circle: tuple[float, float, float], rng: np.random.Generator, *, r_lo: float,
            r_hi: float, max_points: int):
    """Refit on the band around ``circle`` whose half-width follows the band's robust spread:
    ``(cx, cy, r, band)`` or None when it leaves the radii looked for."""
    cx, cy, r = circle
    band = max(2.0, 0.3 * r)
    for _ in range(4):
        d = np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - r
        inl = np.flatnonzero(np.abs(d) <= band)
        if len(inl) < 8:
            return None
        if len(inl) > max_points:
            inl = rng.choice(inl, max_points, replace=False)
        spread = max(1.4826 * float(np.median(np.abs(d[inl] - np.median(d[inl])))), 0.5)
        cx, cy, r = _geometric(xy[inl], (cx, cy, r), spread)
        if not r_lo <= r <= r_hi:
            return None
        d = np.hypot(xy[inl, 0] - cx, xy[inl, 1] - cy) - r
        spread = 1.4826 * float(np.median(np.abs(d - np.median(d))))
        band = max(2.0, 2.5 * spread)
    return cx, cy, r, band


def _on_circle(xs: np.ndarray, ys: np.ndarray, cx: float, cy: float, r: float, band: float) -> np.ndarray:
    """(n,) bool: which occupied pixels (xs, ys: (n,) columns and rows) lie within ``band`` of the
    circle (cx, cy, r)."""
    reach = r + band
    near = np.flatnonzero((np.abs(xs + 0.5 - cx) <= reach) & (np.abs(ys + 0.5 - cy) <= reach))
    d = np.abs(np.hypot(xs[near] + 0.5 - cx, ys[near] + 0.5 - cy) - r)
    out = np.zeros(len(xs), bool)
    out[near[d <= band]] = True
    return out


def _interior(mask_int: np.ndarray, cx: float, cy: float, radius: float) -> int:
    """Occupied pixels inside the square inscribed in the disc of ``radius`` (an integral-image
    look-up: the disc's inside without its band)."""
    h, w = mask_int.shape[0] - 1, mask_int.shape[1] - 1
    half = radius / np.sqrt(2)
    x0, x1 = int(np.clip(np.ceil(cx - half), 0, w)), int(np.clip(np.floor(cx + half), 0, w))
    y0, y1 = int(np.clip(np.ceil(cy - half), 0, h)), int(np.clip(np.floor(cy + half), 0, h))
    if x1 <= x0 or y1 <= y0:
        return 0
    return int(mask_int[y1, x1] - mask_int[y0, x1] - mask_int[y1, x0] + mask_int[y0, x0])


def find_rings(image: np.ndarray, *, pixel: float, params: RingParams | None = None,
               occupancy: np.ndarray | None = None) -> list[Ring]:
    """The rings of one slice image.

    Parameters
    ----------
    image : (h, w) uint8
        The slice (0: no point).
    pixel : float
        Its pixel size, m.
    params : RingParams, optional
    occupancy : (h + 1, w + 1) int32, optional
        The slice's :func:`~slicetrack.detection.windows.occupancy_integral`, when the caller has it
        (the cascade made it for its windows; a slice's is 4 bytes a pixel).

    Returns
    -------
    list of Ring
        In the order found (components by label, then circles within one).
    """
    p = params or RingParams()
    if pixel <= 0:
        raise ParameterError(f"pixel {pixel}: must be positive")
    mask = np.asarray(image) > 0
    if not mask.any():
        return []
    r_lo, r_hi = p.min_radius / pixel, p.max_radius / pixel
    link = int(round(p.link / pixel))
    binary = mask.view(np.uint8)
    joined = cv2.dilate(binary, np.ones((2 * link + 1,) * 2, np.uint8)) if link else binary
    n_lab, labels, stats = label_components(joined)
    del joined
    ys_all, xs_all = np.nonzero(mask)
    lab_all = labels[ys_all, xs_all]
    del labels                              # whole-slice arrays, let go before the integral is made
    integral = occupancy_integral(mask) if occupancy is None else occupancy
    del mask, binary
    rng = np.random.default_rng(p.seed)
    # the ellipses draw from their own stream: turning them on leaves every circle's draws as they were
    erng = np.random.default_rng([p.seed, 1])
    order = np.argsort(lab_all, kind="stable")
    starts = np.searchsorted(lab_all[order], np.arange(n_lab + 1))
    used = np.zeros(len(xs_all), bool)      # pixels of a ring found already
    rings: list[Ring] = []
    for k in range(1, n_lab):
        w, h = stats[k - 1, cv2.CC_STAT_WIDTH], stats[k - 1, cv2.CC_STAT_HEIGHT]
        if max(w, h) < r_lo:                 # an arc of min_coverage of a circle is about r across
            continue
        for _ in range(p.max_rings):
            sel = order[starts[k]:starts[k + 1]]
            sel = sel[~used[sel]]
            if len(sel) < 12:
                break
            xy = np.stack([xs_all[sel] + 0.5, ys_all[sel] + 0.5], axis=1)
            found = _circle_ring(xy, xs_all, ys_all, integral, rng, p, r_lo=r_lo, r_hi=r_hi, extent=max(w, h))
            # an ellipse where no circle is, or where a circle holds only one end of an ellipse (a
            # tilted pipe's cut: the end of its major axis fits a circle of about its minor half-axis)
            if p.max_aspect > 1 and min(w, h) >= r_lo and (found is None or found[0].coverage < 0.75):
                ellipse = _ellipse_ring(xy, xs_all, ys_all, erng, p, r_lo=r_lo, r_hi=r_hi, extent=max(w, h))
                if ellipse is not None and (found is None or _better_as_ellipse(ellipse[0], found[0])):
                    found = ellipse
            if found is None:
                break
            rings.append(found[0])
            used[found[1]] = True
    return rings


def _better_as_ellipse(ellipse: Ring, circle: Ring) -> bool:
    """Whether an ellipse explains a component's pixels better than the circle found there: a
    quarter more inliers (the circle held one end of it), or nearly as many with half the wobble
    (a noisy half ellipse fits a wide circle's band too, but the circle misses it sector by sector)."""
    return ellipse.n >= 1.25 * circle.n or (ellipse.n >= 0.9 * circle.n and ellipse.wobble <= 0.5 * circle.wobble)


def _circle_ring(xy: np.ndarray, xs: np.ndarray, ys: np.ndarray, integral: np.ndarray, rng: np.random.Generator,
                 p: RingParams, *, r_lo: float, r_hi: float, extent: float) -> tuple[Ring, np.ndarray] | None:
    """The circular ring among a component's free pixels ``xy`` (n, 2), with the slice's pixels
    (xs, ys: (m,) columns and rows) it holds as an (m,) bool, or None."""
    c = _best_circle(xy, rng, r_lo=r_lo, r_hi=min(r_hi, 2 * extent), hypotheses=p.hypotheses, max_points=p.max_points)
    if c is None:
        return None
    fit = _refine(xy, c, rng, r_lo=r_lo, r_hi=r_hi, max_points=p.max_points)
    if fit is None:
        return None
    cx, cy, r, band = fit
    # the circle's pixels anywhere in the slice: a vessel's sparse far side is often a component of its own
    on = _on_circle(xs, ys, cx, cy, r, band)
    pts = np.stack([xs[on] + 0.5, ys[on] + 0.5], axis=1)
    ring = _judge(pts, _interior(integral, cx, cy, r - band - 1.0), cx, cy, r, band, p)
    return None if ring is None else (ring, on)


def _ellipse_ring(xy: np.ndarray, xs: np.ndarray, ys: np.ndarray, rng: np.random.Generator, p: RingParams, *,
                  r_lo: float, r_hi: float, extent: float) -> tuple[Ring, np.ndarray] | None:
    """As :func:`_circle_ring` for an ellipse of aspect 1.15..``max_aspect`` (a tilted cylinder's
    cut): RANSAC on 5 pixels, a geometric refit, then the circle's tests in the frame where the
    ellipse's major axis is shrunk to its minor one."""
    e = _best_ellipse(xy, rng, r_lo=r_lo, r_hi=min(r_hi, extent), max_aspect=p.max_aspect,
                      hypotheses=p.hypotheses, max_points=min(p.max_points, 1000),
                      min_inliers=p.min_density * p.min_coverage * 2 * np.pi)
    if e is None:
        return None
    e = _refine_ellipse(xy, e, rng, max_points=min(p.max_points, 1000))
    if e is None or e[2] < _MIN_ASPECT * e[3] or e[2] > p.max_aspect * e[3] or not r_lo <= e[3] <= r_hi:
        return None                                       # near round: the circle was refused already
    ex, ey, major, minor, phi = e
    k = major / minor
    v = np.array(e)
    d = _ellipse_distance(xy, v)
    d = d[np.abs(d) <= max(2.0, 0.3 * minor)]
    if len(d) < 12:
        return None
    band = max(2.0, 2.5 * 1.4826 * float(np.median(np.abs(d - np.median(d)))))
    # the slice's pixels within the band of the ellipse (px from it), and in the frame where it is
    # the circle of radius ``minor`` about 0 for their angles and the inside
    reach = (minor + band) * k + 2
    near = np.flatnonzero((np.abs(xs + 0.5 - ex) <= reach) & (np.abs(ys + 0.5 - ey) <= reach))
    orig = np.stack([xs[near] + 0.5, ys[near] + 0.5], axis=1)
    dist = _ellipse_distance(orig, v)
    hit = np.abs(dist) <= band
    loc = _shrink(orig, ex, ey, phi, k)
    half = max(minor - band - 1.0, 0.0) / np.sqrt(2)
    inside = int(((np.abs(loc[:, 0]) <= half) & (np.abs(loc[:, 1]) <= half)).sum() / k)  # shrunk: k-fold denser
    # an ellipse's perimeter (Ramanujan's) holds more inliers than the circle of its minor half-axis
    perimeter = np.pi * (3 * (major + minor) - np.sqrt((3 * major + minor) * (major + 3 * minor)))
    ring = _judge(loc[hit], inside, 0.0, 0.0, minor, band, p, residuals=dist[hit], box_points=orig[hit],
                  count_scale=2 * np.pi * minor / perimeter)
    if ring is None:
        return None
    on = np.zeros(len(xs), bool)
    on[near[hit]] = True
    return replace(ring, cx=ex, cy=ey, aspect=float(k), angle=float(phi)), on


def _judge(pts: np.ndarray, inside: int, cx: float, cy: float, r: float, band: float, p: RingParams, *,
           residuals: np.ndarray | None = None, box_points: np.ndarray | None = None,
           count_scale: float = 1.0) -> Ring | None:
    """The ring of inlier pixels ``pts`` (n, 2) on circle (cx, cy, r) of half-width ``band``, with
    ``inside`` occupied pixels in its inscribed square, or None when it fails a test.

    For an ellipse, ``pts`` are in the frame where it is that circle, and ``residuals`` (n,) are
    the pixels' distances from the ellipse itself (px; default: from the circle), ``box_points``
    (n, 2) the same pixels in the image (default ``pts``), which the box is made of, and
    ``count_scale`` what an inlier counts for in the density and interior tests (the circle's
    perimeter over the ellipse's)."""
    if band > p.max_band * r:
        return None
    ang = np.arctan2(pts[:, 1] - cy, pts[:, 0] - cx)
    sector = ((ang + np.pi) / (2 * np.pi) * p.sectors).astype(np.int64) % p.sectors
    per = np.bincount(sector, minlength=p.sectors)
    coverage = float((per >= 2).mean())
    if coverage < p.min_coverage:
        return None
    counted = len(pts) * count_scale
    if counted < p.min_density * coverage * 2 * np.pi * r:
        return None
    interior = inside / counted
    if interior > p.max_interior:
        return None
    d = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) - r if residuals is None else residuals
    peak = float((np.abs(d) <= band / 2).mean())
    order = np.argsort(sector, kind="stable")
    cuts = np.searchsorted(sector[order], np.arange(p.sectors + 1))
    med = np.array([np.median(d[order[a:b]]) for a, b in zip(cuts[:-1], cuts[1:]) if b - a >= 2])
    wobble = float(np.median(np.abs(med)) / band)
    if wobble > p.max_wobble or peak < p.min_peak:
        return None
    density = counted / (coverage * 2 * np.pi * r)
    bp = pts if box_points is None else box_points
    x0, y0 = np.floor(bp.min(axis=0))
    x1, y1 = np.ceil(bp.max(axis=0))
    box = np.array([x0 + 1, y0 + 1, x1 - x0, y1 - y0], float)
    quality = float(np.clip((coverage - p.min_coverage) / (1 - p.min_coverage), 0, 1) * (1 - interior / p.max_interior))
    return Ring(cx, cy, r, band, coverage, interior, box, quality, peak, density, len(pts), wobble)


class RingStage:
    """The ring stage of a detector: :func:`find_rings` at the slices' pixel size.

    Parameters
    ----------
    params : RingParams
    pixel : float
        Pixel size of the slices the detector reads, m.
    """

    def __init__(self, params: RingParams, *, pixel: float) -> None:
        if pixel <= 0:
            raise ParameterError(f"pixel {pixel}: must be positive")
        self.params = params
        self.pixel = float(pixel)

    def find(self, image: np.ndarray, *, occupancy: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(boxes (n, 4) MOT, quality (n,) in 0..1)`` of the rings of one slice image (``occupancy``:
        its occupancy integral, when the caller has it)."""
        rings = find_rings(image, pixel=self.pixel, params=self.params, occupancy=occupancy)
        return (np.array([r.box for r in rings], float).reshape(-1, 4),
                np.array([r.quality for r in rings], float))
