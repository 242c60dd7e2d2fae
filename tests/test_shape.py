"""Circle arcs: the compiled circle fit, and growing a box on an arc to the whole ring."""

import cv2
import numpy as np

from slicetrack.detection.shape import _kasa, extend_arcs
from slicetrack.geometry.cylinder_fit import circle_fit_2d


def _box(ys, xs):
    return np.array([xs.min() + 1, ys.min() + 1, xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)


def _fit(xs, ys):
    cx, cy, r = _kasa(np.asarray(xs, float), np.asarray(ys, float), np.ones(len(xs), np.bool_), len(xs))
    return None if r <= 0 else (cx, cy, r)


def test_the_compiled_circle_fit_is_the_shared_algebraic_one():
    a = np.linspace(-0.6, 0.6, 50)
    rng = np.random.default_rng(1)
    xs, ys = 30 + 20 * np.cos(a) + rng.normal(0, 0.3, 50), -5 + 20 * np.sin(a) + rng.normal(0, 0.3, 50)
    np.testing.assert_allclose(_fit(xs, ys), circle_fit_2d(np.stack([xs, ys], 1), refine=False)[:3], rtol=1e-6)
    cx, cy, r = _fit(30 + 20 * np.cos(a), -5 + 20 * np.sin(a))
    assert abs(cx - 30) < 1e-9 and abs(cy + 5) < 1e-9 and abs(r - 20) < 1e-9
    assert _fit(np.arange(10.0), 2 * np.arange(10.0)) is None          # collinear
    assert _fit(np.array([1.0, 2.0]), np.array([1.0, 2.0])) is None    # too few


def test_a_dense_arc_grows_to_its_sparse_far_side():
    img = np.zeros((260, 260), np.uint8)
    near, far = np.linspace(-1.0, 1.0, 300), np.linspace(1.2, 2 * np.pi - 1.2, 30)
    pts = [(np.round(130 + 90 * np.sin(a)).astype(int), np.round(130 + 90 * np.cos(a)).astype(int)) for a in (near, far)]
    for ys, xs in pts:
        img[ys, xs] = 255
    dense, whole = _box(*pts[0]), _box(np.r_[pts[0][0], pts[1][0]], np.r_[pts[0][1], pts[1][1]])
    img[5, 5:250] = 255                                      # a strip above, not on the circle
    out, changed = extend_arcs(img, np.stack([dense, whole]))
    assert changed.tolist() == [True, False]
    np.testing.assert_allclose(out[0], whole, atol=1)
    np.testing.assert_array_equal(out[1], whole)


def test_boxes_that_hold_no_arc_stay():
    img = np.zeros((100, 300), np.uint8)
    img[40:42, 10:290] = 255                                 # a strip
    img[70:90, 20:40] = 255                                  # a filled block
    rng = np.random.default_rng(0)
    img[rng.integers(0, 30, 40), rng.integers(100, 200, 40)] = 255    # scattered noise
    boxes = np.array([[11.0, 41.0, 280.0, 2.0], [21.0, 71.0, 20.0, 20.0], [101.0, 1.0, 100.0, 30.0],
                      [250.0, 90.0, 3.0, 3.0]])
    out, changed = extend_arcs(img, boxes)
    assert not changed.any()
    np.testing.assert_array_equal(out, boxes)


def test_a_strip_among_parallel_strips_stays():
    # a strip of a pipe rack, bowed a little: a circle of radius 2900 px passes through its pixels
    # within the inlier band (4 % of the radius, 116 px), and so it does through the strips beside it
    img = np.zeros((700, 1700), np.uint8)
    rng = np.random.default_rng(3)
    x = rng.uniform(50, 1550, 8000)
    for off in (0, 108, 216):
        y = 100 + off + 2900 - np.sqrt(2900.0 ** 2 - (x - 800) ** 2) + rng.normal(0, 1, len(x))
        img[np.clip(np.round(y).astype(int), 0, 699), x.astype(int)] = 255
        if off == 0:
            ys, xs = np.round(y).astype(int), x.astype(int)
    strip = _box(ys, xs)
    assert _fit(xs + 0.5, ys + 0.5)[2] < 2 * strip[2]        # the fit alone would take the rack
    out, changed = extend_arcs(img, strip[None])
    assert not changed[0]
    np.testing.assert_array_equal(out[0], strip)


def test_a_ring_beside_another_object_grows_only_along_its_circle():
    img = np.zeros((200, 300), np.uint8)
    cv2.ellipse(img, (100, 100), (50, 50), 0, -60, 60, 255, 1)      # the arc seen
    cv2.ellipse(img, (100, 100), (50, 50), 0, 100, 260, 255, 1)     # the rest, beyond a gap
    cv2.rectangle(img, (160, 20), (280, 180), 255, 1)               # a box beside it
    ys, xs = np.nonzero(img[:, :155])
    arc = np.array([125.0, 55.0, 27.0, 91.0])
    out, changed = extend_arcs(img, arc[None])
    assert changed[0]
    np.testing.assert_allclose(out[0], _box(ys, xs), atol=1)
