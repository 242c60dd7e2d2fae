"""Box overlap and non-maximum suppression."""

from __future__ import annotations

import numpy as np

from slicetrack.geometry.boxes import iou, iou_matrix, nms


def test_iou_values():
    assert iou((1, 1, 10, 10), (1, 1, 10, 10)) == 1.0
    assert iou((1, 1, 10, 10), (11, 1, 10, 10)) == 0.0
    assert abs(iou((1, 1, 10, 10), (6, 1, 10, 10)) - 50 / 150) < 1e-12
    assert iou((1, 1, 0, 10), (1, 1, 0, 10)) == 0.0
    m = iou_matrix(np.array([[0, 0, 4, 4], [2, 2, 4, 4]]), np.array([[0, 0, 4, 4], [10, 10, 1, 1], [2, 2, 2, 2]]))
    assert m.shape == (2, 3)
    np.testing.assert_allclose(m, [[1, 0, 4 / 16], [4 / 28, 0, 4 / 16]])


def test_nms_keeps_the_best_box():
    boxes = np.array([[10, 10, 20, 20], [11, 11, 20, 20], [12, 10, 20, 20], [100, 100, 5, 5], [101, 100, 5, 5]])
    scores = np.array([0.5, 0.9, 0.7, 0.3, 0.4])
    keep = nms(boxes, scores, threshold=0.5)
    assert list(keep) == [1, 4]
    assert list(nms(boxes, scores, threshold=0.99)) == [1, 2, 0, 4, 3]
    assert list(nms(boxes, scores, max_keep=1)) == [1]
    assert nms(np.zeros((0, 4)), np.zeros(0)).size == 0
