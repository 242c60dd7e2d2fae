"""The compiled Huber circle fit follows SciPy's least_squares step for step."""

import numpy as np
import pytest

from slicetrack.geometry.circle_trf import _pairwise_sum, huber_circle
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


@pytest.mark.parametrize("seed", range(4))
def test_huber_circle_is_scipys_least_squares(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        xy, start, fs = _problem(rng)
        want = geometric_circle_2d(xy, start, loss="huber", f_scale=fs, max_nfev=50)
        got = huber_circle(xy, start, f_scale=fs, max_nfev=50)
        assert np.allclose(got, want, rtol=1e-9, atol=1e-9)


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
