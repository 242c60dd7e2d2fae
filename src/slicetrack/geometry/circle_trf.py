"""The robust geometric circle fit of the ring stage, compiled.

``scipy.optimize.least_squares(method="trf", loss="huber")`` on the residuals ``|p - c| - r`` of a
few hundred pixels spends about 4 ms a call in Python, and the ring stage makes about 60 such fits
a slice. :func:`huber_circle` runs the same algorithm, step for step, as one compiled function:
SciPy's trust-region reflective method without bounds (``trf_no_bounds``) with its exact
trust-region solver (one SVD of the scaled Jacobian per iteration, More's iteration on the
Levenberg-Marquardt parameter), ``x_scale`` 1, the Huber loss of ``f_scale`` with Triggs' scaling
of the Jacobian, and SciPy's default tolerances (``ftol = xtol = gtol = 1e-8``). Sums are
NumPy's pairwise sums; dot products and the SVD are BLAS and LAPACK calls as there, so the
iterates agree with SciPy's to rounding (a test holds them to 1e-9 px on rings of pixels).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["huber_circle"]

_EPS = float(np.finfo(float).eps)


def huber_circle(xy: np.ndarray, start, *, f_scale: float = 1.0, max_nfev: int = 100,
                 ftol: float = 1e-8, xtol: float = 1e-8, gtol: float = 1e-8) -> np.ndarray:
    """The circle ``(cx, cy, r)`` minimising the Huber loss of the geometric residuals
    ``|p - (cx, cy)| - r`` of points ``xy``, from ``start``.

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
    return _trf(p, x0, float(f_scale), int(max_nfev), float(ftol), float(xtol), float(gtol))


@numba.njit(cache=True, nogil=True)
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


@numba.njit(cache=True, nogil=True)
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


@numba.njit(cache=True, nogil=True)
def _residuals(p, x):  # pragma: no cover - compiled
    f = np.empty(len(p))
    for i in range(len(p)):
        f[i] = np.hypot(p[i, 0] - x[0], p[i, 1] - x[1]) - x[2]
    return f


@numba.njit(cache=True, nogil=True)
def _jacobian(p, x):  # pragma: no cover - compiled
    J = np.empty((len(p), 3))
    for i in range(len(p)):
        dx, dy = p[i, 0] - x[0], p[i, 1] - x[1]
        d = max(np.hypot(dx, dy), 1e-12)
        J[i, 0] = -dx / d
        J[i, 1] = -dy / d
        J[i, 2] = -1.0
    return J


@numba.njit(cache=True, nogil=True)
def _huber_cost(f, fs):  # pragma: no cover - compiled
    """SciPy's ``loss_function(f, cost_only=True)``: 0.5 fs^2 sum(rho0(z))."""
    rho0 = np.empty(len(f))
    for i in range(len(f)):
        t = f[i] / fs
        z = t * t
        rho0[i] = z if z <= 1 else 2 * np.sqrt(z) - 1
    return 0.5 * (fs * fs) * _pairwise_sum(rho0)


@numba.njit(cache=True, nogil=True)
def _robust(J, f, fs):  # pragma: no cover - compiled
    """SciPy's loss_function(f) then scale_for_robust_loss_function: (cost, J scaled, f scaled)."""
    m = len(f)
    rho0 = np.empty(m)
    for i in range(m):
        t = f[i] / fs
        z = t * t
        if z <= 1:
            r0, r1, r2 = z, 1.0, 0.0
        else:
            r0, r1, r2 = 2 * np.sqrt(z) - 1, z ** -0.5, -0.5 * z ** -1.5
        r0 *= fs * fs
        r2 /= fs * fs
        rho0[i] = r0
        s = r1 + 2 * r2 * (f[i] * f[i])
        if s < _EPS:
            s = _EPS
        s = np.sqrt(s)
        f[i] *= r1 / s
        J[i, 0] *= s
        J[i, 1] *= s
        J[i, 2] *= s
    return 0.5 * _pairwise_sum(rho0)


@numba.njit(cache=True, nogil=True)
def _norm(v):  # pragma: no cover - compiled
    return np.sqrt(np.dot(v, v))


@numba.njit(cache=True, nogil=True)
def _phi(alpha, suf, s, delta):  # pragma: no cover - compiled
    denom = s * s + alpha
    p_norm = _norm(suf / denom)
    terms = np.empty(len(s))
    for i in range(len(s)):
        terms[i] = (suf[i] * suf[i]) / denom[i] ** 3.0
    return p_norm - delta, -_pairwise_sum(terms) / p_norm


@numba.njit(cache=True, nogil=True)
def _trust_region_step(n, m, uf, s, V, delta, alpha):  # pragma: no cover - compiled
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
        alpha = max(0.001 * alpha_upper, (alpha_lower * alpha_upper) ** 0.5)
    for _ in range(10):
        if alpha < alpha_lower or alpha > alpha_upper:
            alpha = max(0.001 * alpha_upper, (alpha_lower * alpha_upper) ** 0.5)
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


@numba.njit(cache=True, nogil=True)
def _trf(p, x0, fs, max_nfev, ftol, xtol, gtol):  # pragma: no cover - compiled
    """SciPy's trf_no_bounds, tr_solver "exact", x_scale 1, the Huber loss."""
    n = 3
    m = len(p)
    x = x0.copy()
    f = _residuals(p, x)
    nfev = 1
    J = _jacobian(p, x)
    cost = _robust(J, f, fs)
    g = np.dot(J.T, f)
    delta = _norm(x0)
    if delta == 0:
        delta = 1.0
    alpha = 0.0
    status = -1                                  # None in SciPy
    while True:
        if np.max(np.abs(g)) < gtol:
            status = 1
        if status != -1 or nfev == max_nfev:
            break
        U, s, Vt = np.linalg.svd(J, full_matrices=False)
        V = Vt.T.copy()
        uf = np.dot(U.T, f)
        actual = -1.0
        x_new = x
        f_new = f
        cost_new = cost
        while actual <= 0 and nfev < max_nfev:
            step, alpha = _trust_region_step(n, m, uf, s, V, delta, alpha)
            Js = np.dot(J, step)
            predicted = -(0.5 * np.dot(Js, Js) + np.dot(step, g))
            x_new = x + step
            f_new = _residuals(p, x_new)
            nfev += 1
            step_norm = _norm(step)
            if not np.all(np.isfinite(f_new)):
                delta = 0.25 * step_norm
                continue
            cost_new = _huber_cost(f_new, fs)
            actual = cost - cost_new
            # update_tr_radius
            if predicted > 0:
                ratio = actual / predicted
            elif predicted == actual == 0:
                ratio = 1.0
            else:
                ratio = 0.0
            delta_new = delta
            if ratio < 0.25:
                delta_new = 0.25 * step_norm
            elif ratio > 0.75 and step_norm > 0.95 * delta:
                delta_new = delta * 2.0
            # check_termination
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
            J = _jacobian(p, x)
            _robust(J, f, fs)
            g = np.dot(J.T, f)
    return x
