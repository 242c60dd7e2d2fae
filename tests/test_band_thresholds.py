"""Per size band thresholds of the last stage (slicetrack.trainer.band_thresholds)."""
import itertools

import numpy as np
import pytest

from slicetrack.errors import ParameterError
from slicetrack.trainer.band_thresholds import band_thresholds


def _kept(scores, t):
    return int((np.asarray(scores) >= t).sum())


def test_the_budget_goes_to_the_band_where_false_proposals_buy_the_most_hits():
    # band 0: each false proposal comes with nothing below it; band 1: each one opens three hits
    hits = [np.array([0.99, 0.98]), np.array([0.97, 0.96, 0.95, 0.85, 0.84, 0.83])]
    false = [np.array([0.97, 0.96, 0.95]), np.array([0.9, 0.8])]
    al = band_thresholds(hits, false, 2)
    # band 0 keeps its two hits above its best false one; band 1 spends one false proposal (0.9)
    # and keeps all six hits: its threshold goes just above its next false one (0.8)
    assert al.false.tolist() == [0, 1]
    assert al.hits.tolist() == [2, 6]
    assert al.thresholds[0] > 0.97 and 0.8 < al.thresholds[1] <= 0.83
    # one threshold for both at the same budget (just above the third best false, 0.95) keeps 4
    assert al.hits.sum() == 8


def test_the_allocation_is_the_best_of_every_split_of_the_budget():
    rng = np.random.default_rng(3)
    for trial in range(20):
        B = int(rng.integers(1, 4))
        hits = [rng.uniform(0.5, 1.0, int(rng.integers(0, 12))) for _ in range(B)]
        false = [rng.uniform(0.4, 1.0, int(rng.integers(0, 8))) for _ in range(B)]
        allowed = int(rng.integers(0, 10))
        al = band_thresholds(hits, false, allowed, floor=0.3)
        assert al.false.sum() <= allowed
        for b in range(B):
            assert al.hits[b] == _kept(hits[b], al.thresholds[b])
            assert al.false[b] == _kept(false[b], al.thresholds[b])
            assert 0.3 <= al.thresholds[b] <= 1.0
        # brute force over every threshold each band could take (just above one of its false
        # proposals, or the floor)
        options = [sorted({0.3, *[np.nextafter(x, np.inf) for x in f if x >= 0.3]}) for f in false]
        best = max(sum(_kept(h, t) for h, t in zip(hits, ts))
                   for ts in itertools.product(*options)
                   if sum(_kept(f, t) for f, t in zip(false, ts)) <= allowed)
        assert al.hits.sum() == best


def test_no_budget_keeps_only_what_scores_above_every_false_proposal():
    al = band_thresholds([np.array([0.9, 0.7])], [np.array([0.8])], 0)
    assert al.hits.tolist() == [1] and al.false.tolist() == [0]
    assert 0.8 < al.thresholds[0] <= 0.9


def test_bad_arguments_are_refused():
    with pytest.raises(ParameterError):
        band_thresholds([], [], 3)
    with pytest.raises(ParameterError):
        band_thresholds([np.zeros(1)], [np.zeros(1), np.zeros(1)], 3)
    with pytest.raises(ParameterError):
        band_thresholds([np.zeros(1)], [np.zeros(1)], -1)
    with pytest.raises(ParameterError):
        band_thresholds([np.zeros(1)], [np.zeros(1)], 1, floor=0.9, ceiling=0.5)
