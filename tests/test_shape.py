"""The shape features of windows: a ring arc, a strip and a piece of either."""

import cv2
import numpy as np

from slicetrack.detection.shape import SHAPE_FEATURES, shape_features

COL = {name: k for k, name in enumerate(SHAPE_FEATURES)}


def _ring(size=200, centre=(100, 100), radius=60, arc=(0, 360), thickness=2):
    img = np.zeros((size, size), np.uint8)
    cv2.ellipse(img, centre, (radius, radius), 0, arc[0], arc[1], 255, thickness)
    return img


def _box(img):
    ys, xs = np.nonzero(img)
    return np.array([[xs.min() + 1, ys.min() + 1, xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]], float)


def test_a_whole_ring_fits_its_window():
    img = _ring()
    f = shape_features(img, _box(img))[0]
    assert f[COL["circle_inliers"]] > 0.95
    assert f[COL["circle_cover"]] == 1.0 and f[COL["circle_gap"]] == 0.0
    assert abs(f[COL["circle_radius"]] - 1.0) < 0.05            # the radius is half the window
    assert abs(f[COL["circle_cx"]]) < 0.03 and abs(f[COL["circle_cy"]]) < 0.03
    assert f[COL["circle_outside"]] < 0.02
    assert f[COL["arc_fill_x"]] > 0.95 and f[COL["arc_fill_y"]] > 0.95
    assert f[COL["circle_rms"]] < 0.03


def test_an_arc_knows_its_circle_goes_beyond_the_window():
    img = _ring(arc=(-80, 80))               # the right-hand side of a circle: the scanner saw only that
    f = shape_features(img, _box(img))[0]
    assert f[COL["circle_inliers"]] > 0.95
    assert 0.4 < f[COL["circle_cover"]] < 0.55 and f[COL["circle_gap"]] > 0.4
    assert f[COL["circle_outside"]] > 0.3     # the fitted circle reaches far out of the window's left side
    assert f[COL["circle_cx"]] < -0.5


def test_a_ring_with_a_neighbour_is_less_of_a_circle():
    img = _ring(size=260)
    alone = shape_features(img, _box(img))[0]
    cv2.line(img, (5, 180), (250, 180), 255, 2)                  # a pipe running past inside the window
    box = np.array([[40.0, 40.0, 122.0, 142.0]])
    near = shape_features(img, box)[0]
    assert near[COL["circle_inliers"]] < alone[COL["circle_inliers"]] - 0.1
    assert near[COL["circle_outside"]] < 0.1          # the refit on inliers still finds the ring


def test_a_strip_along_its_window():
    img = np.zeros((60, 400), np.uint8)
    img[20:22, 10:390] = 255                                     # the two sides of a horizontal pipe
    img[38:40, 10:390] = 255
    f = shape_features(img, _box(img))[0]
    assert f[COL["axis_ratio"]] < 0.1 and f[COL["axis_along"]] > 0.99
    assert f[COL["edge_share"]] > 0.95 and f[COL["middle_share"]] == 0.0
    assert f[COL["length_cover"]] == 1.0
    half = shape_features(img, np.array([[11.0, 21.0, 190.0, 19.0]]))[0]   # a piece of it
    assert half[COL["length_cover"]] == 1.0 and half[COL["edge_share"]] > 0.95
    img[:, 150:250] = 0                                         # a gap in the strip
    gap = shape_features(img, _box(img))[0]
    assert gap[COL["length_cover"]] < 0.8


def test_empty_and_tiny_windows_and_offsets():
    img = np.zeros((50, 50), np.uint8)
    img[10, 10] = img[11, 11] = 255
    f = shape_features(img, np.array([[1.0, 1.0, 30.0, 30.0], [40.0, 40.0, 5.0, 5.0]]))
    assert f.shape == (2, len(SHAPE_FEATURES))
    assert np.isnan(f[:, 1:]).all() and np.isclose(f[0, 0], np.log1p(2)) and f[1, 0] == 0.0
    big = _ring(size=300, centre=(200, 150))
    crop = big[50:260, 100:300]
    whole = shape_features(big, _box(big))
    local = shape_features(crop, _box(big), offset=(100, 50))
    np.testing.assert_allclose(whole, local)
