"""The compiled Huber circle fit follows SciPy's least_squares step for step."""

import numpy as np
import pytest

from slicetrack.geometry.trf import _pairwise_sum, huber_circle
from slicetrack.geometry.cylinder_fit import geometric_circle_2d


def _problem(rng):
    r = rng.uniform(5, 150)
    n = int(rng.integers(10, 900))
    ang = rng.uniform(0, rng.uniform(1, 2 * np.pi), n)
    xy = np.c_[100 + r * np.cos(ang), 80 + r * np.sin(ang)] + rng.normal(0, rng.uniform(0.2, 0.15 * r), (n, 2))
    if rng.random() < 0.3:                                        # clutter
        xy[: n // 4] = rng.uniform(0, 300, (n // 4, 2))
    xy = np.round(xy) + 0.5                                       # pixel centres, as the ring stage has them
    start = np.array([100, 80, r]) + rng.normal(0, 0.2 * r, 3)
    return xy, start, max(rng.uniform(0.3, 5), 0.5)


def _huber_cost(p, xy, fs):
    z = ((np.hypot(xy[:, 0] - p[0], xy[:, 1] - p[1]) - p[2]) / fs) ** 2
    return 0.5 * fs**2 * np.where(z <= 1, z, 2 * np.sqrt(z) - 1).sum()


@pytest.mark.parametrize("seed", range(4))
def test_huber_circle_is_scipys_least_squares(seed):
    # Step for step: the same cost to 1e-9 and the same circle to 1e-5 (relative). Not to the last
    # bit: the SVD here is of R (J = QR) through numba's LAPACK, SciPy's of J through its own build,
    # and rounding that differs between LAPACK builds grows over 50 steps along the flat direction
    # of a near-straight arc (radius 2e4 pixels: 1.5e-6 with SciPy 1.17's OpenBLAS). A step taken
    # otherwise than SciPy's moves the circle by far more than that.
    rng = np.random.default_rng(seed)
    for _ in range(40):
        xy, start, fs = _problem(rng)
        want = geometric_circle_2d(xy, start, loss="huber", f_scale=fs, max_nfev=50)
        got = huber_circle(xy, start, f_scale=fs, max_nfev=50)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-9)
        assert _huber_cost(got, xy, fs) == pytest.approx(_huber_cost(want, xy, fs), rel=1e-9)


def test_huber_circle_finds_the_circle_through_clutter():
    rng = np.random.default_rng(7)
    ang = rng.uniform(0, 2 * np.pi, 400)
    xy = np.c_[40 + 25 * np.cos(ang), -10 + 25 * np.sin(ang)] + rng.normal(0, 0.3, (400, 2))
    xy = np.r_[xy, rng.uniform(-40, 120, (120, 2))]
    cx, cy, r = huber_circle(xy, (35, -5, 20), f_scale=1.0)
    assert abs(cx - 40) < 0.5 and abs(cy + 10) < 0.5 and abs(abs(r) - 25) < 0.5     # clutter pulls a little


def test_a_single_evaluation_returns_the_start():
    xy = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0]])
    assert huber_circle(xy, (0.3, 0.1, 2.0), max_nfev=1).tolist() == [0.3, 0.1, 2.0]


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 127, 128, 129, 130, 1000, 4097, 65537])
def test_pairwise_sum_is_numpys_sum_bit_for_bit(n):
    rng = np.random.default_rng(n)
    v = rng.standard_normal(n) * 10.0 ** rng.uniform(-6, 6, n)
    assert _pairwise_sum(v) == np.sum(v)


def _cylinder_problem(rng, loss):
    from slicetrack.geometry.cylinder_fit import _Model
    from slicetrack.geometry.sampling import orthonormal_frame

    r, length, n = rng.uniform(0.02, 1.0), rng.uniform(0.3, 6), int(rng.integers(30, 6000))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    u, v, w = orthonormal_frame(axis)
    ang, h = rng.uniform(0, rng.uniform(1.5, 2 * np.pi), n), rng.uniform(0, length, n)
    pts = (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v) * r + h[:, None] * w
    pts += rng.normal(0, rng.uniform(0.001, 0.05) * r, pts.shape)
    if rng.random() < 0.4:
        k = n // 5
        pts[:k] = rng.uniform(-2 * r, 2 * r, (k, 3)) + rng.uniform(0, length) * w
    pts -= pts.mean(axis=0)
    a0 = axis + rng.normal(0, 0.05, 3)
    a0 /= np.linalg.norm(a0)
    c0 = rng.normal(0, 0.1 * r, 3)
    c0 -= (c0 @ a0) * a0
    return pts, _Model(a0, c0), np.array([0, 0, 0, 0, r * rng.uniform(0.7, 1.3)]), min(0.005, 0.05 * r)


@pytest.mark.parametrize("loss", ["soft_l1", "huber", "cauchy", "linear"])
def test_cylinder_least_squares_is_scipys_with_jacobian_scaling(loss):
    from scipy.optimize import least_squares

    from slicetrack.geometry.trf import cylinder_least_squares

    rng = np.random.default_rng(len(loss))
    agree = 0
    for _ in range(25):
        pts, model, x0, fs = _cylinder_problem(rng, loss)
        want = least_squares(model.residuals, x0, jac=model.jacobian, args=(pts,), loss=loss, f_scale=fs,
                             max_nfev=200, x_scale="jac", method="trf")
        x, nfev, status = cylinder_least_squares(pts, model.frame, x0, loss=loss, f_scale=fs, max_nfev=200)
        assert 1 <= nfev <= 200 and 0 <= status <= 4
        # the same minimum: where rounding ends the walk a step apart (ftol on a flat cost), the
        # costs are still the same to 1e-7
        cost = least_squares(model.residuals, x, jac=model.jacobian, args=(pts,), loss=loss, f_scale=fs,
                             max_nfev=1).cost
        assert abs(cost - want.cost) <= 1e-7 * want.cost
        agree += np.allclose(x, want.x, rtol=1e-7, atol=1e-8) and nfev == want.nfev and status == want.status
    assert agree >= 20            # the same path nearly always


def test_cylinder_least_squares_stops_at_max_nfev_with_status_0():
    from slicetrack.geometry.trf import cylinder_least_squares

    pts, model, x0, fs = _cylinder_problem(np.random.default_rng(3), "soft_l1")
    x, nfev, status = cylinder_least_squares(pts, model.frame, x0 * 1.3, f_scale=fs, max_nfev=2)
    assert nfev == 2 and status == 0 and np.all(np.isfinite(x))


def test_cylinder_least_squares_stops_with_status_minus_2_once_the_radius_passes_max_radius():
    from slicetrack.geometry.trf import cylinder_least_squares

    pts, model, x0, fs = _cylinder_problem(np.random.default_rng(3), "soft_l1")
    free = cylinder_least_squares(pts, model.frame, x0, f_scale=fs, max_nfev=200)
    assert free[2] >= 1                                     # converges at its radius
    x, nfev, status = cylinder_least_squares(pts, model.frame, x0, f_scale=fs, max_nfev=200,
                                             max_radius=0.5 * abs(free[0][4]))
    assert status == -2 and abs(x[4]) > 0.5 * abs(free[0][4]) and nfev < free[1]
    same = cylinder_least_squares(pts, model.frame, x0, f_scale=fs, max_nfev=200, max_radius=2 * abs(free[0][4]))
    assert np.array_equal(same[0], free[0]) and same[1:] == free[1:]


def test_cylinder_residuals_are_the_numpy_formulas_on_the_chart():
    """``cylinder_residuals``: ``distance to the line - radius`` on the 5-number chart, as the numpy
    formula gives them (to rounding: that one's dot products go through BLAS)."""
    from slicetrack.geometry.sampling import orthonormal_frame
    from slicetrack.geometry.trf import cylinder_residuals

    rng = np.random.default_rng(3)
    a0 = np.array([0.2, -0.4, 0.9]) / np.linalg.norm([0.2, -0.4, 0.9])
    u, v, a0 = orthonormal_frame(a0)
    c0 = np.array([0.5, -1.0, 2.0])
    frame = np.stack([u, v, a0, c0])
    x = np.array([0.03, -0.02, 0.1, -0.05, 0.4])
    pts = rng.normal(size=(5000, 3)) * 2
    nvec = a0 + x[0] * u + x[1] * v
    a = nvec / np.linalg.norm(nvec)
    c = c0 + x[2] * u + x[3] * v
    w = pts - c
    expected = np.sqrt(np.clip(np.einsum("ij,ij->i", w, w) - (w @ a) ** 2, 0, None)) - x[4]
    got = cylinder_residuals(pts, frame, x)
    assert got.shape == (5000,) and got.dtype == np.float64
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    # a point on the line: distance 0, not the square root of a rounding error below it
    assert cylinder_residuals(c[None, :] + 3.0 * a, frame, x)[0] == pytest.approx(-x[4], abs=1e-7)
