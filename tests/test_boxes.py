"""Box overlap and non-maximum suppression."""

from __future__ import annotations

import numpy as np

import pytest

from slicetrack.geometry.boxes import intersection_matrix, iou, iou_matrix, nms, suppress_contained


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


def test_suppress_contained_drops_a_box_inside_a_larger_better_one():
    # a wide pipe's strip (0) holds one of its side lines (1), whose IoU with it (0.15) NMS lets through
    boxes = np.array([[0, 0, 100, 40], [10, 34, 80, 6], [0, 0, 50, 40], [200, 0, 10, 10], [60, 10, 30, 10]], float)
    assert iou(boxes[0], boxes[1]) < 0.4
    scores = np.array([0.9, 0.8, 0.95, 0.5, 0.99])
    keep = suppress_contained(boxes, scores, share=0.8)
    # 2 (best after 4) is not held by 0: only half of it lies inside, and 0 scores lower anyway;
    # 1 lies inside 0 (kept, better, 13x the area): dropped; 4 scores best: kept whatever holds it
    assert list(keep) == [4, 2, 0, 3]
    # a holder no larger than 1.2x the box does not drop it (that is NMS's job)
    twin = np.array([[0, 0, 10, 10], [0, 0, 10, 11]], float)
    assert list(suppress_contained(twin, np.array([0.5, 0.9]), share=0.8)) == [1, 0]
    assert list(suppress_contained(twin, np.array([0.5, 0.9]), share=0.8, area_ratio=1.05)) == [1]
    # below the share, kept
    half = np.array([[0, 0, 100, 100], [90, 0, 20, 20]], float)
    assert intersection_matrix(half[1:], half[:1])[0, 0] / 400 == 0.5
    assert list(suppress_contained(half, np.array([0.9, 0.5]), share=0.8)) == [0, 1]
    assert list(suppress_contained(half, np.array([0.9, 0.5]), share=0.5)) == [0]
    assert suppress_contained(np.zeros((0, 4)), np.zeros(0), share=0.8).size == 0
    with pytest.raises(ValueError):
        suppress_contained(boxes, scores, share=0.0)


def test_suppress_contained_is_greedy_and_nested_in_score():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 200, (300, 2))
    wh = rng.uniform(2, 80, (300, 2))
    boxes, scores = np.c_[xy, wh], rng.uniform(0, 1, 300)
    keep = suppress_contained(boxes, scores, share=0.8)
    assert np.all(np.diff(scores[keep]) <= 0)                       # best first
    kept = boxes[keep]
    inside = intersection_matrix(kept, kept) / (kept[:, 2] * kept[:, 3])[:, None]
    area = kept[:, 2] * kept[:, 3]
    held = (inside >= 0.8) & (area[None] >= 1.2 * area[:, None])     # [i, j]: kept box i inside kept box j
    assert not np.tril(held, -1).any()                               # none inside a better kept one
    assert np.triu(held, 1).any()                                    # (a better one inside a worse one stays)
    assert len(keep) < len(boxes)
    # a box held only by a box that was itself dropped stays (only kept boxes suppress)
    chain = np.array([[0, 0, 100, 100], [5, 5, 60, 60], [10, 10, 20, 20], [300, 0, 10, 10]], float)
    assert list(suppress_contained(chain, np.array([0.9, 0.8, 0.7, 0.1]), share=0.8)) == [0, 3]
    chain2 = np.array([[0, 0, 100, 100], [5, 5, 60, 60], [70, 70, 20, 20]], float)
    assert list(suppress_contained(chain2[1:], np.array([0.8, 0.7]), share=0.8)) == [0, 1]
    # the boxes kept above a score are those kept from the boxes above it alone (a cut after the
    # suppression is the suppression of the cut), as for NMS
    for floor in (0.2, 0.5, 0.8):
        up = np.flatnonzero(scores >= floor)
        sub = up[suppress_contained(boxes[up], scores[up], share=0.8)]
        assert list(sub) == [i for i in keep if scores[i] >= floor]
