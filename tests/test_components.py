"""Connected components with compiled boxes against OpenCV's own statistics."""

import cv2
import numpy as np
import pytest

from slicetrack.detection.components import label_components, pixel_boxes


def _blobs(seed: int, shape=(180, 240), density=0.02) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = (rng.random(shape) < density).astype(np.uint8)
    return cv2.dilate(img, np.ones((rng.integers(1, 6), rng.integers(1, 6)), np.uint8))


@pytest.mark.parametrize("seed", range(6))
def test_labels_and_stats_are_opencvs(seed):
    img = _blobs(seed)
    n0, lab0, st0, _ = cv2.connectedComponentsWithStats(img, connectivity=8)
    n, lab, st = label_components(img)
    assert n == n0 > 10
    assert np.array_equal(lab, lab0)
    assert st.dtype == st0.dtype and np.array_equal(st, st0[1:])
    assert label_components(img, stats=False)[2] is None


def test_empty_and_full_images():
    n, lab, st = label_components(np.zeros((5, 7), np.uint8))
    assert n == 1 and not lab.any() and st.shape == (0, 5)
    n, lab, st = label_components(np.ones((5, 7), np.uint8))
    assert n == 2 and st.tolist() == [[0, 0, 7, 5, 35]]


def test_pixel_boxes_are_the_extent_of_each_labels_pixels():
    raw = _blobs(3, density=0.004)
    grown = cv2.dilate(raw, np.ones((9, 9), np.uint8))
    n, lab, _ = label_components(grown)
    ys, xs = np.nonzero(raw)
    boxes, counts = pixel_boxes(lab, n, ys, xs)
    assert len(boxes) == n - 1 and counts.sum() == len(xs)
    for k in range(1, n):
        yy, xx = ys[lab[ys, xs] == k], xs[lab[ys, xs] == k]
        assert counts[k - 1] == len(xx) > 0
        assert boxes[k - 1].tolist() == [xx.min(), yy.min(), xx.max() + 1, yy.max() + 1]
