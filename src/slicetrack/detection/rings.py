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
   the same rings) at a tolerance of a share of the radius, then algebraic refits on the pixels in a
   band whose half-width follows the band's own robust spread (thin at low noise, wide at high).
   The inliers of an accepted circle leave the component and the next circle is looked for.
3. **Tests.** A circle is a ring when its inliers cover ``min_coverage`` of its angle (an elbow's
   arc spans 90 degrees, a vessel seen from one side 180), its band is thin against its radius,
   its interior is empty (a filled disc or a box's face is no ring), and its arc is dense enough.

A ring's box is the extent of its inlier pixels; its score maps its quality (coverage, emptiness)
onto the cascade's scale above the final threshold, and it joins the cascade's proposals, labelled
invariant, before the last non-maximum suppression.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from slicetrack.detection.windows import occupancy_integral
from slicetrack.errors import ParameterError
from slicetrack.geometry.cylinder_fit import geometric_circle_2d

__all__ = ["RingParams", "Ring", "RingStage", "find_rings"]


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
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 < self.min_radius < self.max_radius:
            raise ParameterError(f"ring radii {self.min_radius}..{self.max_radius}: need 0 < min < max")
        if not 0 < self.min_coverage <= 1 or not 0 < self.max_band < 1:
            raise ParameterError("min_coverage must be in (0, 1] and max_band in (0, 1)")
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


def _geometric(xy: np.ndarray, start: tuple[float, float, float], scale: float) -> tuple[float, float, float]:
    """Geometric circle (cx, cy, r) of points (n, 2) with a Huber loss at ``scale`` px (trust-region
    steps), from ``start``. The algebraic fit alone is pulled inwards on a short noisy arc, and a
    RANSAC circle on a noisy annulus can be far off: plain Gauss-Newton steps from it run away to a
    line."""
    q = geometric_circle_2d(xy, start, loss="huber", f_scale=max(scale, 0.5), max_nfev=50)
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


def find_rings(image: np.ndarray, *, pixel: float, params: RingParams | None = None) -> list[Ring]:
    """The rings of one slice image.

    Parameters
    ----------
    image : (h, w) uint8
        The slice (0: no point).
    pixel : float
        Its pixel size, m.
    params : RingParams, optional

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
    joined = cv2.dilate(mask.astype(np.uint8), np.ones((2 * link + 1,) * 2, np.uint8)) if link else mask.astype(
        np.uint8)
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(joined, connectivity=8)
    integral = occupancy_integral(mask)
    rng = np.random.default_rng(p.seed)
    ys_all, xs_all = np.nonzero(mask)
    lab_all = labels[ys_all, xs_all]
    order = np.argsort(lab_all, kind="stable")
    starts = np.searchsorted(lab_all[order], np.arange(n_lab + 1))
    used = np.zeros(len(xs_all), bool)      # pixels of a ring found already
    rings: list[Ring] = []
    for k in range(1, n_lab):
        w, h = stats[k, cv2.CC_STAT_WIDTH], stats[k, cv2.CC_STAT_HEIGHT]
        if max(w, h) < r_lo:                 # an arc of min_coverage of a circle is about r across
            continue
        for _ in range(p.max_rings):
            sel = order[starts[k]:starts[k + 1]]
            sel = sel[~used[sel]]
            if len(sel) < 12:
                break
            xy = np.stack([xs_all[sel] + 0.5, ys_all[sel] + 0.5], axis=1)
            c = _best_circle(xy, rng, r_lo=r_lo, r_hi=min(r_hi, 2 * max(w, h)), hypotheses=p.hypotheses,
                             max_points=p.max_points)
            if c is None:
                break
            fit = _refine(xy, c, rng, r_lo=r_lo, r_hi=r_hi, max_points=p.max_points)
            if fit is None:
                break
            cx, cy, r, band = fit
            # the circle's pixels anywhere in the slice: a vessel's sparse far side is often a
            # component of its own
            on = _on_circle(xs_all, ys_all, cx, cy, r, band)
            ring = _judge(np.stack([xs_all[on] + 0.5, ys_all[on] + 0.5], axis=1), integral, cx, cy, r, band, p)
            if ring is None:
                break
            rings.append(ring)
            used[on] = True
    return rings


def _judge(pts: np.ndarray, integral: np.ndarray, cx: float, cy: float, r: float, band: float,
           p: RingParams) -> Ring | None:
    """The ring of inlier pixels ``pts`` (n, 2) on circle (cx, cy, r) of half-width ``band``, or None
    when it fails a test."""
    if band > p.max_band * r:
        return None
    ang = np.arctan2(pts[:, 1] - cy, pts[:, 0] - cx)
    sector = ((ang + np.pi) / (2 * np.pi) * p.sectors).astype(np.int64) % p.sectors
    per = np.bincount(sector, minlength=p.sectors)
    coverage = float((per >= 2).mean())
    if coverage < p.min_coverage:
        return None
    if len(pts) < p.min_density * coverage * 2 * np.pi * r:
        return None
    inside = _interior(integral, cx, cy, r - band - 1.0)
    interior = inside / len(pts)
    if interior > p.max_interior:
        return None
    d = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) - r
    peak = float((np.abs(d) <= band / 2).mean())
    order = np.argsort(sector, kind="stable")
    cuts = np.searchsorted(sector[order], np.arange(p.sectors + 1))
    med = np.array([np.median(d[order[a:b]]) for a, b in zip(cuts[:-1], cuts[1:]) if b - a >= 2])
    wobble = float(np.median(np.abs(med)) / band)
    if wobble > p.max_wobble or peak < p.min_peak:
        return None
    density = len(pts) / (coverage * 2 * np.pi * r)
    x0, y0 = np.floor(pts.min(axis=0))
    x1, y1 = np.ceil(pts.max(axis=0))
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

    def find(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(boxes (n, 4) MOT, quality (n,) in 0..1)`` of the rings of one slice image."""
        rings = find_rings(image, pixel=self.pixel, params=self.params)
        return (np.array([r.box for r in rings], float).reshape(-1, 4),
                np.array([r.quality for r in rings], float))
