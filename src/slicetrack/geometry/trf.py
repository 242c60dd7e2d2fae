"""SciPy's trust-region reflective least squares, compiled, for the two small dense fits we run
thousands of times: the ring stage's circle and the recovery's cylinder.

``scipy.optimize.least_squares(method="trf")`` spends most of a small problem's time in Python:
about 4 ms a circle fit of a few hundred pixels (the ring stage makes about 60 a slice) and 35 ms
a cylinder fit (the recovery of a medium plant makes about a thousand). The functions here run the
same algorithm, step for step, as compiled code: SciPy's ``trf_no_bounds`` with its exact
trust-region solver (one SVD of the scaled Jacobian an iteration, More's iteration on the
Levenberg-Marquardt parameter), ``x_scale`` 1 or ``"jac"``, the robust losses ``linear``,
``huber``, ``soft_l1`` and ``cauchy`` with Triggs' scaling of the Jacobian, and SciPy's default
tolerances (``ftol = xtol = gtol = 1e-8``). Sums are NumPy's pairwise sums and dot products and
the SVD are BLAS and LAPACK calls as in SciPy, so the iterates agree with SciPy's to rounding
(bit for bit for the circle on this machine's builds; tests hold both to 1e-9).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["LOSS_CODES", "huber_circle", "cylinder_least_squares", "cylinder_residuals"]

_EPS = float(np.finfo(float).eps)

#: SciPy's loss names and their codes here
LOSS_CODES = {"linear": 0, "huber": 1, "soft_l1": 2, "cauchy": 3}

_CIRCLE, _CYLINDER = 0, 1

# SciPy squares f_scale with libm's pow (``f_scale ** 2``), which is not always x * x to the last
# bit, and takes ``(a * b) ** 0.5`` of NumPy scalars through pow too; a constant 0.5 exponent would be
# folded into sqrt by the compiler, so both come in as values from Python
_HALF = [0.5]


def huber_circle(xy: np.ndarray, start, *, f_scale: float = 1.0, max_nfev: int = 100) -> np.ndarray:
    """The circle ``(cx, cy, r)`` minimising the Huber loss of the geometric residuals
    ``|p - (cx, cy)| - r`` of points ``xy``, from ``start``: ``least_squares(..., method="trf",
    loss="huber", f_scale=f_scale, max_nfev=max_nfev).x`` with the analytic Jacobian.

    Parameters
    ----------
    xy : (n, 2) float64
    start : (3,)
        ``(cx, cy, r)``.
    f_scale : float
        Residual at which the Huber loss turns from quadratic to linear.
    max_nfev : int
        Residual evaluations allowed, the first at ``start`` included.

    Returns
    -------
    (3,) float64
        The radius may come out negative, as with SciPy: callers take its magnitude.
    """
    p = np.ascontiguousarray(xy, np.float64).reshape(-1, 2)
    x0 = np.array(start, np.float64).reshape(3)
    x, _, _ = _trf(_CIRCLE, p, np.zeros((4, 3)), x0, 1, float(f_scale), int(max_nfev), False, False,
                   1e-8, 1e-8, 1e-8, float(f_scale) ** 2, _HALF[0], np.inf)
    return x


def cylinder_residuals(points: np.ndarray, frame: np.ndarray, x, *, origin: np.ndarray | None = None) -> np.ndarray:
    """The residuals ``distance to axis - radius`` of points from the cylinder ``x`` on the chart
    ``frame``, as :func:`cylinder_least_squares` computes them: one compiled pass, no (n, 3)
    temporaries (on a track of 700 000 points the numpy version's held 0.3 times the cloud's xyz
    array at the recovery's peak).

    Parameters
    ----------
    points : (n, 3) float64
    frame : (4, 3)
        ``u, v, a0, c0`` of the chart.
    x : (5,)
        The cylinder on it.
    origin : (3,), optional
        The chart is relative to it: the residuals of ``points - origin``, bit for bit, without
        that copy of the points.

    Returns
    -------
    (n,) float64
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    fr, xv = np.ascontiguousarray(frame, dtype=np.float64), np.asarray(x, dtype=np.float64)
    if origin is None:
        return _cylinder_residuals(p, fr, xv)
    return _cylinder_residuals_from(p, np.ascontiguousarray(origin, dtype=np.float64), fr, xv)


def cylinder_least_squares(points: np.ndarray, frame: np.ndarray, start, *, loss: str = "soft_l1",
                           f_scale: float = 1.0, max_nfev: int = 200, max_radius: float = np.inf
                           ) -> tuple[np.ndarray, int, int]:
    """The cylinder minimising a robust loss of the residuals ``distance to axis - radius``, on the
    5-number chart of :class:`~slicetrack.geometry.cylinder_fit` (``x_scale="jac"``).

    Parameters
    ----------
    points : (n, 3) float64
    frame : (4, 3) float64
        ``u, v, a0, c0``: the chart's axis ``a0 + x0 u + x1 v`` (normalised) through
        ``c0 + x2 u + x3 v``, radius ``x4``.
    start : (5,)
    loss : {"linear", "huber", "soft_l1", "cauchy"}
    f_scale : float
    max_nfev : int
    max_radius : float
        The iteration stops, with status -2, once an accepted step's radius ``|x4|`` exceeds this
        (a patch the cylinder flattens out on runs off to ever larger radii, and would spend every
        one of ``max_nfev`` evaluations doing so). Infinite: SciPy's iteration, step for step.

    Returns
    -------
    x : (5,) float64
    nfev : int
        Residual evaluations.
    status : int
        SciPy's termination status (0: ``max_nfev`` reached; 1-4 converged), or -2: the radius ran
        past ``max_radius``.
    """
    p = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    fr = np.ascontiguousarray(frame, np.float64).reshape(4, 3)
    x0 = np.array(start, np.float64).reshape(5)
    return _trf(_CYLINDER, p, fr, x0, LOSS_CODES[loss], float(f_scale), int(max_nfev), True, True,
                1e-8, 1e-8, 1e-8, float(f_scale) ** 2, _HALF[0], float(max_radius))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _block_sum(a, lo, n):  # pragma: no cover - compiled
    """NumPy's sum of a block of at most 128 values: eight running sums, then the rest."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    end = n - n % 8
    while i < end:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pairwise_sum(a):  # pragma: no cover - compiled
    """NumPy's pairwise summation of a contiguous float64 vector (``np.sum``), bit for bit: halves
    (cut at a multiple of 8) summed apart down to blocks of 128. Walked with a stack of its own
    (numba's cache does not keep recursive functions)."""
    n = len(a)
    if n <= 128:
        return _block_sum(a, 0, n)
    depth = 64
    lo_s = np.empty(depth, np.int64)
    n_s = np.empty(depth, np.int64)
    state = np.zeros(depth, np.int64)            # 0: left half next, 1: right half next, 2: add up
    val = np.empty(depth)
    top = 0
    lo_s[0], n_s[0], state[0] = 0, n, 0
    result = 0.0
    while top >= 0:
        lo, m = lo_s[top], n_s[top]
        n2 = m // 2
        n2 -= n2 % 8
        if state[top] == 0:
            state[top] = 1
            sub_lo, sub_n = lo, n2
        elif state[top] == 1:
            state[top] = 2
            sub_lo, sub_n = lo + n2, m - n2
        else:                                    # both halves done: their sum goes up a level
            v = val[top]
            top -= 1
            if top < 0:
                result = v
            elif state[top] == 1:
                val[top] = v                     # the left half's sum
            else:
                val[top] = val[top] + v
            continue
        if sub_n <= 128:
            v = _block_sum(a, sub_lo, sub_n)
            if state[top] == 1:
                val[top] = v
            else:
                val[top] = val[top] + v
        else:
            top += 1
            lo_s[top], n_s[top], state[top] = sub_lo, sub_n, 0
    return result


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _circle_residuals(p, x):  # pragma: no cover - compiled
    f = np.empty(len(p))
    for i in range(len(p)):
        f[i] = np.hypot(p[i, 0] - x[0], p[i, 1] - x[1]) - x[2]
    return f


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _circle_jacobian(p, x):  # pragma: no cover - compiled
    J = np.empty((len(p), 3))
    for i in range(len(p)):
        dx, dy = p[i, 0] - x[0], p[i, 1] - x[1]
        d = max(np.hypot(dx, dy), 1e-12)
        J[i, 0] = -dx / d
        J[i, 1] = -dy / d
        J[i, 2] = -1.0
    return J


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _line(fr, x):  # pragma: no cover - compiled
    """The chart's axis direction, its point and the norm before normalising (``_Model.line``)."""
    nvec = (fr[2] + x[0] * fr[0]) + x[1] * fr[1]
    norm = np.sqrt(np.dot(nvec, nvec))
    return nvec / norm, (fr[3] + x[2] * fr[0]) + x[3] * fr[1], norm


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _cylinder_residuals(p, fr, x):  # pragma: no cover - compiled
    a, c, _ = _line(fr, x)
    f = np.empty(len(p))
    for i in range(len(p)):
        w0, w1, w2 = p[i, 0] - c[0], p[i, 1] - c[1], p[i, 2] - c[2]
        wa = w0 * a[0] + w1 * a[1] + w2 * a[2]
        d2 = (w0 * w0 + w1 * w1 + w2 * w2) - wa * wa
        f[i] = np.sqrt(max(d2, 0.0)) - x[4]
    return f


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _cylinder_residuals_from(p, o, fr, x):  # pragma: no cover - compiled
    """:func:`_cylinder_residuals` of ``p - o``, each point's difference made as numpy makes it."""
    a, c, _ = _line(fr, x)
    f = np.empty(len(p))
    for i in range(len(p)):
        w0, w1, w2 = (p[i, 0] - o[0]) - c[0], (p[i, 1] - o[1]) - c[1], (p[i, 2] - o[2]) - c[2]
        wa = w0 * a[0] + w1 * a[1] + w2 * a[2]
        d2 = (w0 * w0 + w1 * w1 + w2 * w2) - wa * wa
        f[i] = np.sqrt(max(d2, 0.0)) - x[4]
    return f


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _cylinder_jacobian(p, fr, x):  # pragma: no cover - compiled
    a, c, norm = _line(fr, x)
    u, v = fr[0], fr[1]
    au = a[0] * u[0] + a[1] * u[1] + a[2] * u[2]
    av = a[0] * v[0] + a[1] * v[1] + a[2] * v[2]
    J = np.empty((len(p), 5))
    for i in range(len(p)):
        w0, w1, w2 = p[i, 0] - c[0], p[i, 1] - c[1], p[i, 2] - c[2]
        wa = w0 * a[0] + w1 * a[1] + w2 * a[2]
        q0, q1, q2 = w0 - wa * a[0], w1 - wa * a[1], w2 - wa * a[2]
        d = max(np.sqrt(q0 * q0 + q1 * q1 + q2 * q2), 1e-12)
        wu = w0 * u[0] + w1 * u[1] + w2 * u[2]
        wv = w0 * v[0] + w1 * v[1] + w2 * v[2]
        J[i, 0] = -wa * (wu - au * wa) / (d * norm)
        J[i, 1] = -wa * (wv - av * wa) / (d * norm)
        J[i, 2] = -(q0 * u[0] + q1 * u[1] + q2 * u[2]) / d
        J[i, 3] = -(q0 * v[0] + q1 * v[1] + q2 * v[2]) / d
        J[i, 4] = -1.0
    return J


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _residuals(kind, p, fr, x):  # pragma: no cover - compiled
    return _circle_residuals(p, x) if kind == _CIRCLE else _cylinder_residuals(p, fr, x)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _jacobian(kind, p, fr, x):  # pragma: no cover - compiled
    return _circle_jacobian(p, x) if kind == _CIRCLE else _cylinder_jacobian(p, fr, x)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _rho(loss, z):  # pragma: no cover - compiled
    """SciPy's rho(z) and its first two derivatives (z = (f / f_scale)^2)."""
    if loss == 1:                                    # huber
        if z <= 1:
            return z, 1.0, 0.0
        return 2 * np.sqrt(z) - 1, z ** -0.5, -0.5 * z ** -1.5
    if loss == 2:                                    # soft_l1 (t ** -0.5 and t ** -1.5 as 1 / sqrt(t):
        t = 1 + z                                    # within an ulp of pow, at a quarter of its time)
        st = np.sqrt(t)
        r1 = 1 / st
        return 2 * (st - 1), r1, -0.5 * r1 / t
    t = 1 + z                                        # cauchy
    return np.log1p(z), 1 / t, -1 / (t * t)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _cost(loss, f, fs, fs2):  # pragma: no cover - compiled
    """SciPy's cost of residuals ``f`` (``loss_function(f, cost_only=True)``)."""
    if loss == 0:
        return 0.5 * np.dot(f, f)
    rho0 = np.empty(len(f))
    for i in range(len(f)):
        t = f[i] / fs
        rho0[i] = _rho(loss, t * t)[0]
    return 0.5 * fs2 * _pairwise_sum(rho0)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _robust(loss, J, f, fs, fs2):  # pragma: no cover - compiled
    """SciPy's ``loss_function(f)`` and ``scale_for_robust_loss_function``: the cost, and J and f
    scaled in place."""
    if loss == 0:
        return 0.5 * np.dot(f, f)
    m, n = J.shape
    rho0 = np.empty(m)
    for i in range(m):
        t = f[i] / fs
        r0, r1, r2 = _rho(loss, t * t)
        r0 *= fs2
        r2 /= fs2
        rho0[i] = r0
        s = r1 + 2 * r2 * (f[i] * f[i])
        if s < _EPS:
            s = _EPS
        s = np.sqrt(s)
        f[i] *= r1 / s
        for j in range(n):
            J[i, j] *= s
    return 0.5 * _pairwise_sum(rho0)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _jac_scale(J, old):  # pragma: no cover - compiled
    """SciPy's compute_jac_scale: (scale, scale_inv), the column norms of J (never below ``old``,
    when given; zero ones made 1 the first time)."""
    m, n = J.shape
    inv = np.zeros(n)
    for i in range(m):                               # NumPy sums axis 0 of a C array row by row
        for j in range(n):
            inv[j] += J[i, j] * J[i, j]
    inv = np.sqrt(inv)
    if old is None:
        for j in range(n):
            if inv[j] == 0:
                inv[j] = 1.0
    else:
        inv = np.maximum(inv, old)
    return 1 / inv, inv


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _norm(v):  # pragma: no cover - compiled
    return np.sqrt(np.dot(v, v))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _phi(alpha, suf, s, delta):  # pragma: no cover - compiled
    denom = s * s + alpha
    p_norm = _norm(suf / denom)
    terms = np.empty(len(s))
    for i in range(len(s)):
        terms[i] = (suf[i] * suf[i]) / denom[i] ** 3.0
    return p_norm - delta, -_pairwise_sum(terms) / p_norm


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _trust_region_step(n, m, uf, s, V, delta, alpha, half):  # pragma: no cover - compiled
    """SciPy's solve_lsq_trust_region (rtol 0.01, 10 iterations): (step, alpha)."""
    suf = s * uf
    full_rank = s[-1] > _EPS * m * s[0] if m >= n else False
    if full_rank:
        p = -np.dot(V, uf / s)
        if _norm(p) <= delta:
            return p, 0.0
    alpha_upper = _norm(suf) / delta
    if full_rank:
        phi, phi_prime = _phi(0.0, suf, s, delta)
        alpha_lower = -phi / phi_prime
    else:
        alpha_lower = 0.0
    if not full_rank and alpha == 0:
        alpha = max(0.001 * alpha_upper, (alpha_lower * alpha_upper) ** half)
    for _ in range(10):
        if alpha < alpha_lower or alpha > alpha_upper:
            alpha = max(0.001 * alpha_upper, (alpha_lower * alpha_upper) ** half)
        phi, phi_prime = _phi(alpha, suf, s, delta)
        if phi < 0:
            alpha_upper = alpha
        ratio = phi / phi_prime
        alpha_lower = max(alpha_lower, alpha - ratio)
        alpha -= (phi + delta) * ratio / delta
        if np.abs(phi) < 0.01 * delta:
            break
    p = -np.dot(V, suf / (s * s + alpha))
    p *= delta / _norm(p)
    return p, alpha


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _trf(kind, p, fr, x0, loss, fs, max_nfev, jac_scale, tall, ftol, xtol, gtol,
         fs2, half, max_radius):  # pragma: no cover - compiled
    """SciPy's trf_no_bounds, tr_solver "exact": (x, nfev, status). ``tall``: the SVD of the scaled
    Jacobian through its QR factorisation (SciPy takes it directly). A cylinder whose accepted
    radius ``|x[4]|`` passes ``max_radius`` stops there, with status -2."""
    x = x0.copy()
    n = len(x)
    f = _residuals(kind, p, fr, x)
    m = len(f)
    nfev = 1
    J = _jacobian(kind, p, fr, x)
    cost = _robust(loss, J, f, fs, fs2)
    g = np.dot(J.T, f)
    if jac_scale:
        scale, scale_inv = _jac_scale(J, None)
    else:
        scale, scale_inv = np.ones(n), np.ones(n)
    delta = _norm(x0 * scale_inv)
    if delta == 0:
        delta = 1.0
    alpha = 0.0
    status = -1                                      # None in SciPy
    while True:
        if np.max(np.abs(g)) < gtol:
            status = 1
        if status != -1 or nfev == max_nfev:
            break
        d = scale
        g_h = d * g
        J_h = J * d
        if tall and m >= n:
            # J_h = Q R and R = U_R S V^T: the SVD of J_h from the small one of R (4x faster on
            # 20 000 x 5; the same singular values and V to rounding), U^T f = U_R^T Q^T f
            Q, R = np.linalg.qr(J_h)
            Ur, s, Vt = np.linalg.svd(R)
            qf = np.zeros(n)
            for j in range(n):                       # Q^T f (LAPACK's Q is column-major)
                acc = 0.0
                for i in range(m):
                    acc += Q[i, j] * f[i]
                qf[j] = acc
            uf = np.dot(Ur.T.copy(), qf)
        else:
            U, s, Vt = np.linalg.svd(J_h, full_matrices=False)
            uf = np.dot(U.T, f)
        V = Vt.T.copy()
        actual = -1.0
        x_new = x
        f_new = f
        cost_new = cost
        while actual <= 0 and nfev < max_nfev:
            step_h, alpha = _trust_region_step(n, m, uf, s, V, delta, alpha, half)
            Js = np.dot(J_h, step_h)
            predicted = -(0.5 * np.dot(Js, Js) + np.dot(step_h, g_h))
            step = d * step_h
            x_new = x + step
            f_new = _residuals(kind, p, fr, x_new)
            nfev += 1
            step_h_norm = _norm(step_h)
            if not np.all(np.isfinite(f_new)):
                delta = 0.25 * step_h_norm
                continue
            cost_new = _cost(loss, f_new, fs, fs2)
            actual = cost - cost_new
            if predicted > 0:                        # update_tr_radius
                ratio = actual / predicted
            elif predicted == actual == 0:
                ratio = 1.0
            else:
                ratio = 0.0
            delta_new = delta
            if ratio < 0.25:
                delta_new = 0.25 * step_h_norm
            elif ratio > 0.75 and step_h_norm > 0.95 * delta:
                delta_new = delta * 2.0
            step_norm = _norm(step)                  # check_termination
            f_ok = actual < ftol * cost and ratio > 0.25
            x_ok = step_norm < xtol * (xtol + _norm(x))
            if f_ok or x_ok:
                status = 4 if f_ok and x_ok else (2 if f_ok else 3)
                break
            alpha *= delta / delta_new
            delta = delta_new
        if actual > 0:
            x = x_new
            f = f_new
            cost = cost_new
            if kind == _CYLINDER and abs(x[4]) > max_radius:
                return x, nfev, -2
            J = _jacobian(kind, p, fr, x)
            _robust(loss, J, f, fs, fs2)
            g = np.dot(J.T, f)
            if jac_scale:
                scale, scale_inv = _jac_scale(J, scale_inv)
    return x, nfev, max(status, 0)
