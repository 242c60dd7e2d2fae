"""Robust least-squares fits: a cylinder to 3D points, a circle to 2D points.

:func:`fit_cylinder` minimises a robust loss (``soft_l1`` or ``huber``, scale in metres) of the
residuals ``distance to the axis - radius`` by SciPy's trust-region reflective least squares
(compiled: :func:`~slicetrack.geometry.trf.cylinder_least_squares`, about 2x faster than
:func:`scipy.optimize.least_squares` with ``x_scale="jac"``, the same minimum to 1e-9), on a
minimal parameterisation of five numbers around the initial guess ``(a0, c0, r0)``: the axis is
``normalize(a0 + alpha u + beta v)`` and the axis line crosses the plane through ``c0``
perpendicular to ``a0`` at ``c0 + s u + t v`` (``u, v`` perpendicular to ``a0``), plus the radius.
The Jacobian is analytic. The ends come from the inliers' extent along the axis.

Without an initial guess, the axis comes from the principal directions of the points: the first
one (PCA) when the points are elongated along it, else the one along which the points project
best onto a circle (an algebraic circle fit, :func:`circle_fit_2d`, with trimming of outliers);
centre and radius come from that circle. Each least-squares round fits the points near the
previous estimate only (see :attr:`CylinderFitParams.gate`).

A fit that cannot be made (too few points, collinear points, no circle in any projection, a radius
that is not finite or larger than the points' cross section, too few inliers, no convergence) is a
returned :class:`CylinderFit` with ``ok=False`` and the ``reason``; only bad input (wrong shapes,
non-finite coordinates, bad parameters) raises :class:`~slicetrack.errors.ParameterError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slicetrack.errors import ParameterError, require_positive
from slicetrack.geometry.cylinders import Cylinder
from slicetrack.geometry.sampling import orthonormal_frame
from slicetrack.geometry.trf import cylinder_least_squares, cylinder_residuals

__all__ = ["LOSSES", "CylinderFitParams", "CylinderFit", "fit_cylinder", "circle_fit_2d", "geometric_circle_2d"]

#: robust losses of :func:`scipy.optimize.least_squares` accepted by :class:`CylinderFitParams`
LOSSES = ("soft_l1", "huber", "cauchy", "linear")


@dataclass(frozen=True)
class CylinderFitParams:
    """Options of :func:`fit_cylinder`.

    Attributes
    ----------
    loss : {"soft_l1", "huber", "cauchy", "linear"}
        Robust loss of the residuals (``linear`` = plain least squares).
    f_scale, f_scale_fraction : float
        Residual scale of the loss: ``min(f_scale, f_scale_fraction * radius)`` (m; the radius of
        the initial guess): residuals well beyond it weigh as outliers. The cap keeps the loss
        sharper than the sagitta of a thin pipe's arc, which a larger, tangent cylinder would
        otherwise fit as well while reaching towards the outliers.
    inlier_fraction, inlier_floor : float
        A point is an inlier when ``|distance to axis - radius| <= max(inlier_fraction * radius,
        inlier_floor)`` (fraction of the radius; floor in m).
    max_iterations : int
        Residual evaluations allowed to each least-squares round (``max_nfev``).
    rounds, gate : int, float
        Least-squares rounds, each on the points within ``gate`` inlier thresholds of the previous
        round's cylinder (the first round: of the initial guess, and within half its radius),
        starting from its solution. The robust loss alone does not stop far outliers all around a
        thin pipe from pulling it: its cost grows linearly with their distance.
    min_points : int
        Fewer points (or, after the fit, fewer inliers) fail with "too few points/inliers".
    min_inlier_fraction : float
        The fit fails when fewer than this fraction of the points are inliers (0..1).
    elongation : float
        Without an initial axis, each principal direction of the points (re-estimated without far
        outliers) is a candidate axis and the points projected along it are fitted by a circle
        (with trimming). The first principal direction (the points' elongation) is kept unless
        another's circle fits ``elongation`` times better (rms per kept fraction of the points): a
        short wide arc is elongated across its axis, a ring or a stubby piece along no direction.
    max_radius_over_extent : float
        The fit is degenerate when the radius exceeds this times the inliers' extent across the
        axis (their chord): an arc of under ~60 degrees or a plane patch does not fix a radius.
    max_points : int
        The initial guess and the least-squares rounds use at most this many of the points (evenly
        spaced in the input order); the inliers, the ends and the rms are computed on all of them.
    runaway_radius : float
        A least-squares round stops, and the fit fails as degenerate, once its radius passes this
        many times the points' extent (the diagonal of their bounding box; 0: never): the cylinder
        is flattening out on a patch of a plane or a beam's face. Such rounds took every one of the
        ``max_iterations`` evaluations before failing as not converged: on medium plant 31 at 3 %
        noise 240 of the recovery's 1 679 rounds, 44 % of its least-squares time. Some come back:
        at 4 times the extent seven fits of medium plant 777 at 3 % that had run past it converged
        later on true pipes, at 20 times two. At 100 the thirteen medium scenes of the benchmark
        keep every cylinder to 1e-9 m (replayed on 2026-12-25), and the recovery of plant 31 takes
        20.3 s instead of 24.9 s (plant 12 at 3 %: 23.4 s instead of 25.1 s).
    """

    loss: str = "soft_l1"
    f_scale: float = 0.005
    f_scale_fraction: float = 0.05
    inlier_fraction: float = 0.1
    inlier_floor: float = 0.005
    max_iterations: int = 200
    rounds: int = 2
    gate: float = 3.0
    min_points: int = 12
    min_inlier_fraction: float = 0.3
    elongation: float = 1.5
    max_radius_over_extent: float = 1.0
    max_points: int = 20000
    runaway_radius: float = 100.0

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise ParameterError(f"cylinder fit loss {self.loss!r}: expected one of {', '.join(LOSSES)}")
        require_positive(self, ("f_scale", "f_scale_fraction", "gate", "inlier_fraction", "inlier_floor",
                                "elongation", "max_radius_over_extent"), what="cylinder fit")
        r = self.runaway_radius
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not r >= 0:
            raise ParameterError(f"cylinder fit runaway-radius {r!r}: must be a number >= 0 (0: never)")
        for name, low in (("max_iterations", 1), ("rounds", 1), ("min_points", 5), ("max_points", 5)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ParameterError(f"cylinder fit {name.replace('_', '-')} {value!r}: must be an integer >= {low}")
        f = self.min_inlier_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0.0 <= f <= 1.0:
            raise ParameterError(f"cylinder fit min-inlier-fraction {f!r}: must be a number in [0, 1]")

    def inlier_threshold(self, radius: float) -> float:
        """Largest ``|distance to axis - radius|`` of an inlier of a cylinder of ``radius``, m."""
        return max(self.inlier_fraction * abs(radius), self.inlier_floor)


def _nan3() -> np.ndarray:
    return np.full(3, np.nan)


@dataclass(frozen=True, eq=False)
class CylinderFit:
    """The result of :func:`fit_cylinder`.

    Attributes
    ----------
    ok : bool
    reason : str
        Why the fit failed ("" when ``ok``).
    p0, p1 : (3,) float64
        Axis end points, in the input's coordinates, ``p0`` at the inliers' lowest axis coordinate;
        the axis points so that its largest component is positive. NaN when the fit failed before
        an axis was found. (Equal for inliers lying in one plane across the axis, e.g. one thin
        slice: :meth:`to_cylinder` then raises.)
    radius : float
    inliers : (n,) bool
        Per input point.
    rms : float
        Root mean square residual of the inliers, m.
    n_inliers : int
    nfev : int
        Residual evaluations spent.
    """

    ok: bool
    reason: str
    p0: np.ndarray = field(default_factory=_nan3)
    p1: np.ndarray = field(default_factory=_nan3)
    radius: float = math.nan
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    rms: float = math.nan
    n_inliers: int = 0
    nfev: int = 0

    @property
    def axis(self) -> np.ndarray:
        """(3,) float64 unit axis (NaN when unknown or of zero length)."""
        d = self.p1 - self.p0
        norm = np.linalg.norm(d)
        return d / norm if norm > 0 else _nan3()

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    def to_cylinder(self, id: int, *, orientation: str = "", score: float = 1.0) -> Cylinder:
        """The fitted cylinder with ``n_points`` = its inlier count.

        Raises
        ------
        ParameterError
            The fit failed or has a zero-length axis.
        """
        if not self.ok:
            raise ParameterError(f"cylinder fit failed ({self.reason}): no cylinder to make")
        return Cylinder(id=id, p0=self.p0, p1=self.p1, radius=self.radius, orientation=orientation,
                        n_points=self.n_inliers, score=score)


# ---------------------------------------------------------------------- circles
_NAN_CIRCLE = (math.nan, math.nan, math.nan, math.nan)


def circle_fit_2d(xy: np.ndarray, *, refine: bool = True) -> tuple[float, float, float, float]:
    """Fit a circle to 2D points: algebraic (Kasa) fit, then geometric refinement.

    The Kasa fit solves ``x^2 + y^2 = 2 cx x + 2 cy y + c`` in the least-squares sense on centred,
    scaled points; the refinement minimises the geometric residuals ``|p - centre| - r``
    (Levenberg-Marquardt), which removes the Kasa fit's bias towards small circles on partial arcs.

    Parameters
    ----------
    xy : (n, 2) array_like
    refine : bool
        Run the geometric refinement.

    Returns
    -------
    cx, cy, r, rms : float
        Centre, radius and rms geometric residual; all NaN when no circle is defined (fewer than 3
        points, coincident or collinear points).

    Raises
    ------
    ParameterError
        ``xy`` is not (n, 2) or holds non-finite values.
    """
    p = np.asarray(xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ParameterError(f"circle fit points of shape {p.shape}: expected (n, 2)")
    if not np.all(np.isfinite(p)):
        raise ParameterError("circle fit points: coordinates must be finite")
    if len(p) < 3:
        return _NAN_CIRCLE
    mean = p.mean(axis=0)
    q = p - mean
    scale = float(np.sqrt(np.mean(np.einsum("ij,ij->i", q, q))))
    if not scale > 0:
        return _NAN_CIRCLE
    q /= scale
    a = np.column_stack([q, np.ones(len(q))])
    b = np.einsum("ij,ij->i", q, q)
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        return _NAN_CIRCLE                                      # collinear
    sol = np.linalg.lstsq(a, b, rcond=None)[0]
    cx, cy = 0.5 * sol[0], 0.5 * sol[1]
    r2 = sol[2] + cx * cx + cy * cy
    if not (math.isfinite(r2) and r2 > 0):
        return _NAN_CIRCLE
    x = np.array([cx, cy, math.sqrt(r2)])
    if refine:
        refined = geometric_circle_2d(q, x, method="lm", max_nfev=100)
        if np.all(np.isfinite(refined)) and refined[2] > 0:
            x = refined
    resid = np.hypot(q[:, 0] - x[0], q[:, 1] - x[1]) - x[2]
    rms = float(np.sqrt(np.mean(resid * resid)))
    return (float(x[0] * scale + mean[0]), float(x[1] * scale + mean[1]), float(x[2] * scale), rms * scale)


def geometric_circle_2d(xy: np.ndarray, start, *, loss: str = "linear", f_scale: float = 1.0,
                        method: str = "trf", max_nfev: int = 100) -> np.ndarray:
    """The circle (cx, cy, r) of least squares of the geometric residuals ``|p - centre| - r`` of
    points (n, 2), from ``start`` (``scipy.optimize.least_squares`` with the analytic Jacobian;
    ``loss`` and ``f_scale`` as there, e.g. a Huber loss against clutter; ``method="lm"`` takes the
    linear loss only). The radius may come out negative: callers take its magnitude or refuse it.

    Returns
    -------
    (3,) float64
    """
    from scipy.optimize import least_squares

    def fun(v: np.ndarray) -> np.ndarray:
        return np.hypot(xy[:, 0] - v[0], xy[:, 1] - v[1]) - v[2]

    def jac(v: np.ndarray) -> np.ndarray:
        dx, dy = xy[:, 0] - v[0], xy[:, 1] - v[1]
        d = np.maximum(np.hypot(dx, dy), 1e-12)
        return np.column_stack([-dx / d, -dy / d, -np.ones(len(xy))])

    # x_scale 1 said outright: SciPy 1.16 changed the default of "lm" to "jac", so these circles
    # moved with the SciPy version installed
    return least_squares(fun, np.asarray(start, float), jac=jac, method=method, loss=loss, f_scale=f_scale,
                         max_nfev=max_nfev, x_scale=1.0).x


# ---------------------------------------------------------------------- cylinders
def _as_vector(value, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"cylinder fit {name} {value!r}: expected three finite numbers")
    return v


def _fail(reason: str, n: int, nfev: int = 0, **kw) -> CylinderFit:
    return CylinderFit(ok=False, reason=reason, inliers=np.zeros(n, bool), nfev=nfev, **kw)


def _project(q: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, v, w = orthonormal_frame(a)
    return q @ u, q @ v, w


def _robust_circle(x: np.ndarray, y: np.ndarray, floor: float, rounds: int = 3
                   ) -> tuple[float, float, float, float, np.ndarray]:
    """A circle fit that tolerates outliers: start from the half of the points nearest their
    median (the dense part), then refit on the points whose residual is within 3 robust sigmas (at
    least ``floor``) of the circle, a few times.

    Returns
    -------
    cx, cy, r, rms, kept
        ``rms`` over the ``kept`` (n,) bool points; NaN circle when none is defined.
    """
    xy = np.column_stack([x, y])
    d = np.hypot(x - np.median(x), y - np.median(y))
    kept = d <= np.quantile(d, 0.5)
    circle = _NAN_CIRCLE
    for _ in range(rounds):                       # algebraic fits while trimming
        if kept.sum() < 3:
            break
        cand = circle_fit_2d(xy[kept], refine=False)
        if not math.isfinite(cand[2]):
            break
        circle = cand
        res = np.abs(np.hypot(x - circle[0], y - circle[1]) - circle[2])
        new = res <= max(3.0 * 1.4826 * float(np.median(res)), floor)
        settled = bool(np.array_equal(new, kept))
        kept = new
        if settled:
            break
    if math.isfinite(circle[2]) and kept.sum() >= 3:  # then one geometric fit
        cand = circle_fit_2d(xy[kept])
        if math.isfinite(cand[2]):
            circle = cand
    if not math.isfinite(circle[2]):
        return (*_NAN_CIRCLE, np.zeros(len(x), bool))
    res = np.hypot(x - circle[0], y - circle[1]) - circle[2]
    rms = float(np.sqrt(np.mean(res[kept] ** 2))) if kept.any() else math.nan
    return circle[0], circle[1], circle[2], rms, kept


def _trimmed_direction(q: np.ndarray, k: int, a: np.ndarray, rounds: int = 2) -> np.ndarray:
    """Re-estimate principal direction ``k`` (0 smallest .. 2 largest) of ``q`` without the points far
    from the bulk of the projection along it (beyond 3 times the median distance to its median)."""
    for _ in range(rounds):
        x, y, _ = _project(q, a)
        d = np.hypot(x - np.median(x), y - np.median(y))
        kept = d <= 3.0 * np.median(d)
        if kept.sum() < 5 or kept.all():
            break
        sub = q[kept] - q[kept].mean(axis=0)
        evals, vecs = np.linalg.eigh(sub.T @ sub)
        if not evals[1] > 1e-12 * max(evals[2], 1e-300):
            break
        a = vecs[:, k]
    return a


def _initial_guess(q: np.ndarray, evecs: np.ndarray, params: CylinderFitParams,
                   axis: np.ndarray | None) -> tuple[np.ndarray, float, float, float] | str:
    """Initial axis and circle (centre in the axis's :func:`orthonormal_frame`, radius) of centred
    points, or the reason why there is none.

    The axis is ``axis`` when given. Otherwise each principal direction of the points is a
    candidate, re-estimated without the far outliers (:func:`_trimmed_direction`), and the points
    projected along it are fitted by a circle (:func:`_robust_circle`). A candidate whose circle is
    larger than the points' chord (a line seen as a huge circle) is dropped; of the others the
    first (the points' elongation) is preferred, and another replaces it only when its circle fits
    better by the factor :attr:`CylinderFitParams.elongation` (rms per kept fraction of the points):
    a short wide arc is elongated across its axis, a ring along no direction.
    """
    floor = params.inlier_floor
    if axis is not None:
        candidates = [axis]
    else:
        candidates = [_trimmed_direction(q, k, evecs[:, k]) for k in (2, 1, 0)]
    best, best_score, too_flat = None, math.inf, None
    for i, a in enumerate(candidates):
        x, y, _ = _project(q, a)
        cx, cy, r, rms, kept = _robust_circle(x, y, floor)
        if not (math.isfinite(r) and r > 0):
            continue
        chord = _chord(x[kept], y[kept])
        if r > params.max_radius_over_extent * chord:      # a flat arc, or a line seen as a huge circle
            if too_flat is None or r / chord < too_flat[0] / too_flat[1]:
                too_flat = (r, chord)
            continue
        score = rms / max(kept.mean(), 1e-3) * (1.0 if i == 0 else params.elongation)
        if score < best_score:
            best, best_score = (a, cx, cy, r), score
    if best is None:
        if too_flat is not None:
            return (f"degenerate: radius {too_flat[0]:.4g} m larger than the points' extent across the axis "
                    f"{too_flat[1]:.4g} m")
        return "degenerate: no circle fits the points projected along the axis"
    return best


def _chord(x: np.ndarray, y: np.ndarray) -> float:
    """Extent of 2D points along their first principal direction."""
    xy = np.column_stack([x - x.mean(), y - y.mean()])
    if len(xy) < 2:
        return 0.0
    _, vecs = np.linalg.eigh(xy.T @ xy)
    t = xy @ vecs[:, -1]
    return float(t.max() - t.min())


class _Model:
    """Residuals ``distance to axis - radius`` and their Jacobian on the 5-number chart."""

    def __init__(self, a0: np.ndarray, c0: np.ndarray) -> None:
        self.u, self.v, self.a0 = orthonormal_frame(a0)
        self.c0 = c0

    @property
    def frame(self) -> np.ndarray:
        """(4, 3) ``u, v, a0, c0``, the chart as :func:`~slicetrack.geometry.trf.cylinder_least_squares`
        takes it."""
        return np.stack([self.u, self.v, self.a0, self.c0])

    def line(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        nvec = self.a0 + x[0] * self.u + x[1] * self.v
        norm = float(np.linalg.norm(nvec))
        return nvec / norm, self.c0 + x[2] * self.u + x[3] * self.v, norm

    def residuals(self, x: np.ndarray, q: np.ndarray) -> np.ndarray:
        return cylinder_residuals(q, self.frame, x)

    def jacobian(self, x: np.ndarray, q: np.ndarray) -> np.ndarray:
        a, c, norm = self.line(x)
        w = q - c
        wa = w @ a
        perp = w - wa[:, None] * a
        d = np.maximum(np.sqrt(np.einsum("ij,ij->i", perp, perp)), 1e-12)
        wu, wv = w @ self.u, w @ self.v
        au, av = float(a @ self.u), float(a @ self.v)
        jac = np.empty((len(q), 5))
        jac[:, 0] = -wa * (wu - au * wa) / (d * norm)
        jac[:, 1] = -wa * (wv - av * wa) / (d * norm)
        jac[:, 2] = -(perp @ self.u) / d
        jac[:, 3] = -(perp @ self.v) / d
        jac[:, 4] = -1.0
        return jac


def circle_along(points: np.ndarray, axis: np.ndarray, *, params: CylinderFitParams | None = None
                 ) -> tuple[np.ndarray, float] | None:
    """The circle ``points`` make seen along ``axis``: a point on the axis through its centre and its
    radius, the start :func:`fit_cylinder` takes from an axis alone (a robust circle fit of the
    projected points); None when that circle is degenerate (fewer than ``params.min_points``
    points, collinear, or wider than the points' chord allows: a flat arc).

    Parameters
    ----------
    points : (n, 3) array_like
    axis : (3,) array_like
        Need not be of unit length.
    params : CylinderFitParams, optional

    Returns
    -------
    (centre, radius) : ((3,) float64, float) or None
    """
    params = params or CylinderFitParams()
    pts = np.asarray(points, dtype=np.float64)
    a = _as_vector(axis, "axis")
    norm = float(np.linalg.norm(a))
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < params.min_points or not norm > 0:
        return None
    origin = pts.mean(axis=0)
    if len(pts) > params.max_points:         # the sample less the origin: (pts - origin)[sample], bit for bit
        pts = pts[np.linspace(0, len(pts) - 1, params.max_points).astype(np.int64)]
    return circle_along_sample(pts - origin, origin, a / norm, params)


def circle_along_sample(q: np.ndarray, origin: np.ndarray, axis: np.ndarray, params: CylinderFitParams
                        ) -> tuple[np.ndarray, float] | None:
    """:func:`circle_along` from its sample: ``q`` (m, 3) the points, or ``params.max_points`` of
    them evenly spread, less ``origin``, their mean; ``axis`` of unit length."""
    guess = _start_circle(q, np.eye(3), params, axis)
    if isinstance(guess, str):
        return None
    return origin + guess[1], float(guess[2])


def _start_circle(q: np.ndarray, evecs: np.ndarray, params: CylinderFitParams, axis: np.ndarray | None
                  ) -> tuple[np.ndarray, np.ndarray, float] | str:
    """:func:`_initial_guess` as ``(axis, centre, radius)``, the centre (3,) in ``q``'s frame, or the
    reason why there is none."""
    guess = _initial_guess(q, evecs, params, axis)
    if isinstance(guess, str):
        return guess
    a0, cx, cy, r = guess
    u0, v0, _ = orthonormal_frame(a0)
    return a0, cx * u0 + cy * v0, r


def fit_cylinder(points: np.ndarray, *, axis: np.ndarray | None = None, centre: np.ndarray | None = None,
                 radius: float | None = None, params: CylinderFitParams | None = None,
                 overwrite_points: bool = False) -> CylinderFit:
    """Robust least-squares fit of one cylinder to 3D points.

    Parameters
    ----------
    points : (n, 3) array_like
        Points on (part of) the cylinder's surface; outliers are tolerated by the robust loss.
    axis : (3,) array_like, optional
        Initial axis direction. Without it: the first principal direction of the points when they
        are elongated (see :attr:`CylinderFitParams.elongation`), else the principal direction whose
        projection is best fitted by a circle (:func:`circle_fit_2d`).
    centre : (3,) array_like, optional
        Initial point on the axis. Without it: the centre of the circle fitted to the points
        projected along the initial axis.
    radius : float, optional
        Initial radius. Without it: that circle's radius (or, given ``centre``, the median distance
        of the points to the initial axis).
    params : CylinderFitParams, optional
    overwrite_points : bool
        ``points``, when a C-ordered writable float64 array, may be overwritten (centred on their
        mean) instead of copied: the same fit with one copy of the points fewer (a recovered track
        holds up to 800 000 of them). Their values are undefined afterwards.

    Returns
    -------
    CylinderFit
        ``ok=False`` with the ``reason`` when no cylinder can be fitted.

    Raises
    ------
    ParameterError
        ``points`` is not (n, 3) or non-finite; an initial guess is malformed.
    """
    params = params or CylinderFitParams()
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ParameterError(f"cylinder fit points of shape {pts.shape}: expected (n, 3)")
    if not np.all(np.isfinite(pts)):
        raise ParameterError("cylinder fit points: coordinates must be finite")
    n = len(pts)
    if axis is not None:
        axis = _as_vector(axis, "axis")
        if not np.linalg.norm(axis) > 0:
            raise ParameterError(f"cylinder fit axis {axis.tolist()}: has zero length")
    if centre is not None:
        centre = _as_vector(centre, "centre")
    if radius is not None:
        try:
            radius = float(radius)
        except (TypeError, ValueError):
            raise ParameterError(f"cylinder fit radius {radius!r}: must be a positive number (m)") from None
        if not (math.isfinite(radius) and radius > 0):
            raise ParameterError(f"cylinder fit radius {radius!r}: must be a positive number (m)")
    if n < params.min_points:
        return _fail(f"too few points ({n} < {params.min_points})", n)

    origin = pts.mean(axis=0)
    if overwrite_points and pts is points and pts.flags.c_contiguous and pts.flags.writeable:
        q = pts
        q -= origin                  # pts - origin, in place
        src, off = q, None           # where the end reads the points less the origin from
    else:
        q = pts - origin
        src, off = pts, origin
    evals, evecs = np.linalg.eigh(q.T @ q / n)
    evals = np.clip(evals, 0.0, None)
    if not evals[1] > 1e-12 * max(evals[2], 1e-300):
        return _fail("degenerate: collinear points", n)

    if n > params.max_points:     # the rest reads the points less the origin from ``src`` (no copy of all)
        q = q[np.linspace(0, n - 1, params.max_points).astype(np.int64)]

    # ------------------------------------------------------------ initial guess
    if centre is None:
        guess = _start_circle(q, evecs, params, None if axis is None else axis / np.linalg.norm(axis))
        if isinstance(guess, str):
            return _fail(guess, n)
        a0, c0, rc = guess
        r0 = float(radius) if radius is not None else rc
    else:
        if axis is not None:
            a0 = axis / np.linalg.norm(axis)
        else:
            guess = _initial_guess(q, evecs, params, None)
            if isinstance(guess, str):
                return _fail(guess, n)
            a0 = guess[0]
        c0 = centre - origin
        c0 = c0 - (c0 @ a0) * a0
        r0 = radius
        if r0 is None:
            w = q - c0
            wa = w @ a0
            r0 = float(np.median(np.sqrt(np.clip(np.einsum("ij,ij->i", w, w) - wa * wa, 0.0, None))))
    if not (math.isfinite(r0) and r0 > 0):
        return _fail("degenerate: no initial radius", n)

    # ------------------------------------------------------------ robust least squares
    threshold = params.inlier_threshold

    f_scale = min(params.f_scale, params.f_scale_fraction * r0)
    # (the extent of pts - origin: rounding is monotonic, so its max and min are those of pts less origin)
    extent = src.max(axis=0) - src.min(axis=0) if off is None else (src.max(axis=0) - off) - (src.min(axis=0) - off)
    runaway = params.runaway_radius * float(np.linalg.norm(extent)) if params.runaway_radius > 0 else np.inf
    model = _Model(a0, c0)
    x = np.array([0.0, 0.0, 0.0, 0.0, float(r0)])
    nfev, status = 0, 1
    for rnd in range(params.rounds):
        # the points near the current cylinder (the initial guess: within half its radius too)
        gate = params.gate * threshold(x[4])
        if rnd == 0:
            gate = max(gate, 0.5 * abs(x[4]))
        near = np.abs(model.residuals(x, q)) <= gate
        if near.sum() < params.min_points:
            if rnd == 0:
                near[:] = True
            else:
                break
        if rnd:
            a, c, _ = model.line(x)
            model, x = _Model(a, c), np.array([0.0, 0.0, 0.0, 0.0, x[4]])
        # least_squares(model.residuals, x, jac=model.jacobian, loss=params.loss, f_scale=f_scale,
        # max_nfev=params.max_iterations, x_scale="jac", method="trf"), compiled
        x_new, used, status = cylinder_least_squares(q[near], model.frame, x, loss=params.loss, f_scale=f_scale,
                                                     max_nfev=params.max_iterations, max_radius=runaway)
        nfev += int(used)
        if not np.all(np.isfinite(x_new)):
            return _fail("degenerate: the fit diverged (non-finite parameters)", n, nfev)
        if status == -2:
            return _fail(f"degenerate: the radius ran past {params.runaway_radius:g} times the points' extent "
                         f"({runaway:.3g} m): a flat patch, not a cylinder", n, nfev, radius=float(abs(x_new[4])))
        x = x_new
        if status <= 0:
            break

    a, c, _ = model.line(x)
    r = float(abs(x[4]))
    if not (math.isfinite(r) and r > 0):
        return _fail("degenerate: radius not finite", n, nfev)
    if status <= 0:
        return _fail(f"not converged in {params.max_iterations} evaluations", n, nfev, radius=r)
    # the end holds one copy of the inliers' coordinates and their three projections (a track over
    # a floor or a tank holds up to 800 000 points): |resid| in place, its squares the same; qi - c in place
    resid = cylinder_residuals(src, model.frame, x, origin=off)         # of pts - origin
    resid += x[4] - r
    np.abs(resid, out=resid)
    inliers = resid <= threshold(r)
    n_in = int(inliers.sum())
    if n_in < params.min_points:
        return _fail(f"too few inliers ({n_in} < {params.min_points})", n, nfev, radius=r)
    if n_in < params.min_inlier_fraction * n:
        return _fail(f"too few inliers ({n_in} of {n} points, under {params.min_inlier_fraction:g})", n, nfev,
                     radius=r)
    rms = float(np.sqrt(np.mean(resid[inliers] ** 2)))
    del resid
    qi = src[inliers] if off is None else src[inliers] - off
    qi -= c
    xi, yi, _ = _project(qi, a)
    # canonical sense: the largest component of the axis positive
    sense = -a if a[np.argmax(np.abs(a))] < 0 else a
    t = qi @ sense
    del qi
    chord = _chord(xi, yi)
    if r > params.max_radius_over_extent * chord:
        return _fail(f"degenerate: radius {r:.4g} m larger than the inliers' extent across the axis "
                     f"{chord:.4g} m", n, nfev, radius=r)
    a = sense
    p0 = origin + c + t.min() * a
    p1 = origin + c + t.max() * a
    return CylinderFit(ok=True, reason="", p0=p0, p1=p1, radius=r, inliers=inliers, rms=rms, n_inliers=n_in,
                       nfev=nfev)
