"""The strip stage: lines found per direction, chained, paired and trimmed; its classifier's files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from slicetrack.detection.strips import N_FEATURES, N_RELATIONS, N_SHAPE, StripParams, StripStage, strip_candidates, \
    strip_relations, strip_rows
from slicetrack.detection.trees import BoostedTrees
from slicetrack.detection.windows import occupancy_integral
from slicetrack.errors import ParameterError
from slicetrack.geometry.boxes import iou_matrix


def _mot(x0, y0, x1, y1):
    """MOT box of the inclusive pixel range."""
    return np.array([x0 + 1, y0 + 1, x1 - x0 + 1, y1 - y0 + 1], float)


def _has(boxes: np.ndarray, box: np.ndarray) -> bool:
    return bool(len(boxes)) and bool((np.abs(boxes - box).max(axis=1) == 0).any())


def test_the_two_side_lines_of_a_pipe_give_their_union_box():
    img = np.zeros((200, 400), np.uint8)
    img[80, 50:350] = 60                 # the two side lines of a horizontal pipe, 16 px apart
    img[96, 60:340] = 60
    boxes, shape = strip_candidates(img)
    assert _has(boxes, _mot(50, 80, 349, 80)) and _has(boxes, _mot(60, 96, 339, 96))
    assert _has(boxes, _mot(50, 80, 349, 96))            # the pair: the pipe's box
    pair = shape[(np.abs(boxes - _mot(50, 80, 349, 96)).max(axis=1) == 0)][0]
    assert pair[0] == 1 and pair[7] == pytest.approx(np.log1p(16))
    assert shape.shape == (len(boxes), N_SHAPE)


def test_a_vertical_and_a_diagonal_strip_are_found():
    img = np.zeros((300, 300), np.uint8)
    img[20:220, 40] = 50                                   # vertical
    for k in range(150):                                   # 45 degrees, down to the right
        img[100 + k, 100 + k] = 50
    boxes, _ = strip_candidates(img)
    assert _has(boxes, _mot(40, 20, 40, 219))
    diag = _mot(100, 100, 249, 249)
    assert iou_matrix(diag[None], boxes).max() >= 0.9


def test_rings_and_short_pieces_give_no_candidate():
    img = np.zeros((200, 200), np.uint8)
    cv2.circle(img, (60, 60), 10, 80, 1)          # a 0.2 m ring: no line 0.3 m long in it
    img[150, 20:45] = 80                            # a 0.25 m piece
    boxes, _ = strip_candidates(img)
    assert len(boxes) == 0
    assert len(strip_candidates(np.zeros((50, 50), np.uint8))[0]) == 0


def test_a_broken_line_is_chained_and_stray_points_do_not_widen_it():
    img = np.zeros((100, 600), np.uint8)
    img[50, 20:200] = 40
    img[50, 300:500] = 40                 # a 1 m gap: a support's shadow
    img[52, 120] = 40                     # a stray point beside the line
    boxes, shape = strip_candidates(img)
    assert _has(boxes, _mot(20, 50, 199, 50)) and _has(boxes, _mot(300, 50, 499, 50))
    chained = _mot(20, 50, 499, 50)
    assert _has(boxes, chained)
    row = shape[(np.abs(boxes - chained).max(axis=1) == 0)][0]
    assert row[3] == 2 and row[1] == 1.5 and row[6] == pytest.approx(380 / 480)
    # without trimming the stray point widens the first fragment's box past it
    untrimmed, _ = strip_candidates(img, StripParams(trim=0.0, split_rows=0))
    assert _has(untrimmed, _mot(20, 50, 199, 52)) and not _has(untrimmed, _mot(20, 50, 199, 50))


def test_pixel_size_scales_the_lengths():
    img = np.zeros((100, 200), np.uint8)
    img[50, 20:60] = 40                   # 40 px: 0.4 m at 1 cm, 0.2 m at 5 mm
    assert len(strip_candidates(img, pixel=0.01)[0]) == 1
    assert len(strip_candidates(img, pixel=0.005)[0]) == 0


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError):
        StripParams(min_aspect=0.5)
    with pytest.raises(ParameterError):
        StripParams(chain_gaps=(-1.0,))
    p = StripParams(directions=(0.0, 90.0), chain_gaps=(0.0, 2.0))
    assert StripParams.from_json(p.to_json()) == p


def test_the_stage_scores_with_its_trees_and_checks_their_width():
    rng = np.random.default_rng(0)
    img = np.zeros((200, 400), np.uint8)
    img[80, 50:350] = 60
    img[96, 60:340] = 60
    boxes, X = strip_rows(img, occupancy_integral(img), StripParams(), pixel=0.01)
    assert X.shape == (len(boxes), N_FEATURES) and np.isfinite(X[:, N_SHAPE - 1]).all()
    Xt = rng.normal(size=(200, N_FEATURES))
    yt = (Xt[:, 0] > 0).astype(int)
    stage = StripStage(StripParams(), BoostedTrees(max_iter=5).fit(Xt, yt), pixel=0.01)
    b, p = stage.score(img, occupancy_integral(img))
    np.testing.assert_array_equal(b, boxes)
    np.testing.assert_allclose(p, stage.trees.predict_proba(X))
    with pytest.raises(ParameterError):
        StripStage(StripParams(), BoostedTrees(max_iter=5).fit(Xt[:, :10], yt), pixel=0.01)
    # with context trees, they give the score, reading the rows and the first probabilities' relations
    Xc = np.concatenate([Xt, rng.uniform(size=(200, N_RELATIONS))], axis=1)
    yc = (Xc[:, -1] > 0.5).astype(int)
    ctx = BoostedTrees(max_iter=5).fit(Xc, yc)
    staged = StripStage(StripParams(), stage.trees, pixel=0.01, context=ctx)
    b, pc = staged.score(img, occupancy_integral(img))
    first = stage.trees.predict_proba(X)
    np.testing.assert_allclose(pc, ctx.predict_proba(np.concatenate([X, strip_relations(boxes, first)], axis=1)))
    assert staged.score_rows(np.zeros((0, 4)), np.zeros((0, N_FEATURES))).shape == (0,)
    with pytest.raises(ParameterError, match="context"):
        StripStage(StripParams(), stage.trees, pixel=0.01, context=stage.trees)


def test_relations_say_which_candidate_holds_which():
    boxes = np.array([[0, 0, 400, 10],        # a whole strip
                      [10, 0, 150, 10],       # a piece of it
                      [200, 0, 150, 10],      # another piece
                      [0, 0, 390, 10],        # nearly the whole strip again
                      [0, 500, 50, 50]], float)   # a ring elsewhere
    p = np.array([0.3, 0.9, 0.6, 0.2, 0.7])
    r = strip_relations(boxes, p)
    assert r.shape == (5, N_RELATIONS)
    np.testing.assert_allclose(r[:, 5], p)
    # held by a larger candidate: the pieces by the whole strip (0.3) or its near copy (0.2)
    np.testing.assert_allclose(r[:, 0], [0.0, 0.3, 0.3, 0.0, 0.0])
    # holding a smaller one: the whole strip and its copy hold both pieces
    np.testing.assert_allclose(r[:, 1], [0.9, 0.0, 0.0, 0.9, 0.0])
    np.testing.assert_allclose(r[:, 4], [2, 0, 0, 2, 0])
    # near duplicates (IoU >= 0.5) and neighbours (IoU >= 0.3) scoring higher
    np.testing.assert_allclose(r[:, 2], [0.2, 0.0, 0.0, 0.3, 0.0])
    np.testing.assert_allclose(r[:, 3], [2, 0, 0, 3, 0])     # the pieces overlap each by IoU 0.38
    assert strip_relations(np.zeros((0, 4)), np.zeros(0)).shape == (0, N_RELATIONS)


def test_a_line_is_also_proposed_in_pieces_between_the_supports_that_cross_it():
    img = np.zeros((300, 500), np.uint8)
    img[150, 50:450] = 60                   # a pipe's side line ...
    img[60:240, 250] = 60                   # ... crossed by a support
    img[147:154, 120] = 60                  # and a flange's collar (too short to be a line of its own)
    # the crossings alone (the collar's own cut: test_a_flange_collar_cuts_a_run_into_its_pipes)
    boxes, _ = strip_candidates(img, StripParams(split_at_flanges=False))
    assert _has(boxes, _mot(50, 150, 449, 150))                       # the whole line
    left = boxes[(boxes[:, 0] == 51) & (boxes[:, 3] == 1) & (boxes[:, 0] + boxes[:, 2] < 252)]
    right = boxes[(boxes[:, 0] > 250) & (boxes[:, 3] == 1)]
    end = lambda b: b[0] + b[2] - 2                                  # noqa: E731  (0-based last column)
    assert len(left) == 1 and 246 <= end(left[0]) <= 248             # ends at the support
    assert len(right) == 1 and 252 <= right[0, 0] - 1 <= 254 and end(right[0]) == 449
    whole, _ = strip_candidates(img, StripParams(split_at_crossings=False, split_at_flanges=False))
    assert len(whole) < len(boxes)


def _flanged_run(neighbour: bool = False) -> np.ndarray:
    """Two pipes on one line joined by a flange at x 200-204: their side lines 16 px apart, and the
    flange's collar standing 5 px out of each (as the real run of medium plant 12's frame 33)."""
    img = np.zeros((200, 450), np.uint8)
    img[80, 40:420] = 60
    img[96, 40:420] = 60
    img[74:80, 200:205] = 60                 # the collar above the top line ...
    img[97:103, 200:205] = 60                # ... and below the bottom one
    if neighbour:                            # a rack neighbour's line 4 px beside, sparse
        img[76, 40:420:2] = 60
    return img


def test_a_flange_collar_cuts_a_run_into_its_pipes():
    img = _flanged_run()
    boxes, _ = strip_candidates(img, StripParams(split_at_flanges=True))
    # each pipe's two side lines, paired, without the collar's pixels
    assert _has(boxes, _mot(40, 80, 199, 96)) and _has(boxes, _mot(205, 80, 419, 96))
    assert _has(boxes, _mot(40, 80, 199, 80)) and _has(boxes, _mot(205, 96, 419, 96))
    # the run stays a candidate, and without the option it is the only pair
    plain, _ = strip_candidates(img, StripParams(split_at_flanges=False))
    pairs = plain[plain[:, 3] > 10]
    assert not _has(plain, _mot(40, 80, 199, 96)) and not _has(plain, _mot(205, 80, 419, 96))
    assert any(b[2] >= 380 for b in pairs)


def test_a_neighbours_line_beside_a_run_is_no_collar():
    boxes, _ = strip_candidates(_flanged_run(neighbour=True), StripParams(split_at_flanges=True))
    # the sparse line 4 px beside the top one runs the whole length: no cut but the collar's
    assert not any(b[0] > 205 and b[0] + b[2] < 419 for b in boxes if b[2] >= 30)
    assert _has(boxes, _mot(205, 96, 419, 96))


def test_strip_files_from_before_the_flange_option_keep_their_candidates():
    doc = StripParams(split_at_flanges=True).to_json()
    assert doc["split_at_flanges"] is True and StripParams.from_json(doc) == StripParams(split_at_flanges=True)
    del doc["split_at_flanges"]
    assert StripParams.from_json(doc).split_at_flanges is False


def test_a_strip_that_runs_into_an_elbow_is_also_proposed_without_its_bent_end():
    # three real cases (medium plants 12 and 777 at 1 % noise, crops of slices 17, 57 and 9): a
    # horizontal pipe whose left end meets its elbow's ring, a vertical one whose elbow's cut curves
    # off at its top, a vertical strip of a 0.9 m vessel whose head bends away
    data = np.load(Path(__file__).parent / "data" / "bent_ends_medium12_777.npz")
    for k in range(3):
        img, box = data[f"image{k}"], data[f"box{k}"]
        plain, _ = strip_candidates(img, StripParams())
        bent, _ = strip_candidates(img, StripParams(split_at_bends=True))
        assert iou_matrix(box[None], plain).max() < 0.5            # the fragment holds the bend
        assert iou_matrix(box[None], bent).max() >= 0.6            # its piece without it is the pipe
        assert all(_has(bent, b) for b in plain)                   # the whole stays a candidate


def test_a_straight_strip_has_no_bent_end():
    img = np.zeros((200, 400), np.uint8)
    img[80, 50:350] = 60
    img[96, 60:340] = 60
    rng = np.random.default_rng(0)
    img[rng.integers(81, 96, 40), rng.integers(60, 340, 40)] = 60      # points of the pipe's top between
    plain, _ = strip_candidates(img, StripParams())
    bent, _ = strip_candidates(img, StripParams(split_at_bends=True))
    assert len(plain) and len(bent) == len(plain) and all(_has(bent, b) for b in plain)


def test_strip_files_from_before_the_bend_option_read_as_without_it():
    doc = StripParams(split_at_bends=True).to_json()
    assert StripParams.from_json(doc).split_at_bends is True
    del doc["split_at_bends"]
    assert StripParams.from_json(doc) == StripParams()
