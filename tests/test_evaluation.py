"""Proposal evaluation: greedy one-to-one matching, thresholds and the precision-recall curve."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.evaluation.proposals import FrameTruth, evaluate, match_frame


def truth(boxes, flags=None, variant=None, radius=None):
    b = np.asarray(boxes, float)
    return FrameTruth(b, np.ones(len(b), int) if flags is None else np.asarray(flags),
                      np.zeros(len(b), bool) if variant is None else np.asarray(variant, bool),
                      None if radius is None else np.asarray(radius, float))


def test_match_is_one_to_one_best_score_first_and_ignores_boxes_that_do_not_count():
    t = truth([[1, 1, 10, 10], [50, 50, 10, 10], [100, 100, 4, 4]], flags=[1, 1, 0])
    props = np.array([[1, 1, 10, 10],      # hit on gt 0
                      [2, 1, 10, 10],      # duplicate of gt 0: false
                      [100, 100, 4, 4],    # claims the box that does not count: ignored
                      [200, 200, 5, 5]])   # nothing there: false
    scores = np.array([0.5, 0.9, 0.7, 0.6])
    m = match_frame(t, props, scores)
    # the duplicate has the higher score, so it claims gt 0 and the exact box is the false one
    assert m.kind.tolist() == [0, 1, -1, 0]
    assert m.hit_score.tolist() == [0.9, -np.inf, -np.inf]


def test_figures_at_a_threshold_and_the_curve_agree():
    frames = []
    rng = np.random.default_rng(3)
    for k in range(20):
        gt = np.array([[10, 10, 20, 20], [60, 10, 8, 30]], float)
        t = truth(gt, variant=[False, True], radius=[0.05, 0.02])
        props = np.concatenate([gt + rng.normal(0, 0.5, gt.shape), [[150, 150, 10, 10], [300, 10, 5, 5]]])
        scores = np.array([0.9, 0.4, rng.uniform(0, 1), 0.2])
        frames.append((t, match_frame(t, props, scores)))
    ev = evaluate(frames)
    everything = ev.at(0.0)
    assert everything["recall"] == 1.0 and everything["false_per_frame"] == 2.0
    assert everything["recall_invariant"] == 1.0 and everything["recall_variant"] == 1.0
    high = ev.at(0.5)
    assert high["recall"] == 0.5 and high["recall_variant"] == 0.0 and high["recall_invariant"] == 1.0
    assert ev.at(0.5, min_radius=0.03)["recall"] == 1.0      # the variant box is a thin pipe
    assert high["radius_bands"]["0-0.03"] == {"gt": 20, "recall": 0.0}
    # the threshold for at most 0.5 false per frame lets through at most 10 false proposals
    t = ev.threshold_for(0.5)
    assert ev.at(t)["false_per_frame"] <= 0.5 < ev.at(np.nextafter(t, -np.inf) - 1e-9)["false_per_frame"]
    c = ev.curve()
    assert np.all(np.diff(c["recall"]) >= 0) and np.all(np.diff(c["false_per_frame"]) >= 0)
    for i in (0, len(c["threshold"]) // 2, len(c["threshold"]) - 1):
        at = ev.at(c["threshold"][i])
        assert at["recall"] == pytest.approx(c["recall"][i], abs=1e-4)
        assert at["false_per_frame"] == pytest.approx(c["false_per_frame"][i], abs=1e-3)


def test_a_missed_box_is_missed_at_every_threshold():
    """At the lowest threshold (the default) a gt box no proposal claimed is still a miss."""
    t = truth([[1, 1, 10, 10], [50, 50, 10, 10]], variant=[False, True])
    ev = evaluate([(t, match_frame(t, np.array([[1, 1, 10, 10]], float), np.array([0.3])))])
    for at in (ev.at(), ev.at(-np.inf), ev.at(0.0)):
        assert at["recall"] == 0.5 and at["recall_invariant"] == 1.0 and at["recall_variant"] == 0.0
    assert ev.at(0.5)["recall"] == 0.0
