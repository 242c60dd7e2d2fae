"""Training the strip stage: which frames it learns from and its context trees' folds."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.detection.strips import N_FEATURES, N_RELATIONS
from slicetrack.errors import ParameterError
from slicetrack.trainer.detector import DetectorTrainingParams, _strip_frames
from slicetrack.trainer.strips import _context_trees


class _Folder:
    """A sequence folder's stand-in: its path and the frames holding gt."""

    def __init__(self, name: str, frames: range) -> None:
        self.path = name
        self.truth = {f: (np.zeros((0, 4)), np.zeros(0, int), np.zeros(0, bool)) for f in frames}


def test_the_strips_learn_from_every_frame_but_the_held_back_ones(monkeypatch):
    import slicetrack.trainer.detector as trainer

    monkeypatch.setattr(trainer, "frame_truth", lambda folder: folder.truth)
    a, b = _Folder("a", range(1, 31)), _Folder("b", range(1, 31))
    # the verifier takes every 3rd frame of b; every 5th of those is held back
    frames = list(trainer._frames([a], 5, [1])) + list(trainer._frames([b], 5, [3]))
    held = {(fo.path, f) for fo, f, _, h in frames if h}
    assert ("b", 13) in held and ("a", 5) in held
    got = [(fo.path, f) for fo, f, _ in _strip_frames([a, b], frames, 1)]
    assert len(got) == 60 - len(held) and not set(got) & held
    assert ("b", 2) in got                              # a frame the verifier does not read
    every2 = [(fo.path, f) for fo, f, _ in _strip_frames([a, b], frames, 2)]
    assert all(f % 2 == 1 for _, f in every2) and not set(every2) & held
    with pytest.raises(ParameterError):
        DetectorTrainingParams(strip_frame_step=0)


def _frames(rng, n: int, positive: bool):
    """(boxes, rows, labels) of a slice whose positives are the rows with a high first feature."""
    boxes = np.column_stack([rng.uniform(0, 500, (n, 2)), rng.uniform(20, 200, n), rng.uniform(3, 10, n)])
    X = rng.normal(size=(n, N_FEATURES))
    lab = ((X[:, 0] > 0.8) & positive).astype(int)
    lab[rng.uniform(size=n) < 0.1] = -1            # left out of the fits
    return boxes, X, lab


def test_context_trees_read_the_relations_and_need_both_halves():
    rng = np.random.default_rng(1)
    frames = [_frames(rng, 60, True) for _ in range(8)]
    groups = np.array(["s1", "s2"] * 4)
    trees, why = _context_trees(frames, groups, 10, 0)
    assert why == "" and trees.n_features_ == N_FEATURES + N_RELATIONS
    # one sequence: its frames alternate between the halves
    trees, _ = _context_trees(frames, np.array(["s1"] * 8), 10, 0)
    assert trees is not None
    # the strips all in one sequence: the other half's trees have no positive to learn from
    lopsided = [_frames(rng, 60, g == "s1") for g in groups]
    trees, why = _context_trees(lopsided, groups, 10, 0)
    assert trees is None and "half" in why
