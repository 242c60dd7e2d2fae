"""The MDP tracker (Algorithm 1) on small synthetic slice sequences with known cylinders."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.datasets.sidecars import Proposals
from slicetrack.detection.mdp import MDPTracker, TrackerModel, TrackerParams, area_change
from slicetrack.detection.mdp_features import ASSOCIATION_NAMES, association_features, positive_features
from slicetrack.detection.template_tracker import TemplateTracker
from slicetrack.errors import ParameterError

SHAPE = (160, 220)


def ring(img, cx, cy, r, rng):
    phi = rng.uniform(0, 2 * np.pi, int(2 * np.pi * r * 2.5))
    xs = np.round(cx + r * np.cos(phi)).astype(int)
    ys = np.round(cy + r * np.sin(phi)).astype(int)
    ok = (xs >= 0) & (xs < SHAPE[1]) & (ys >= 0) & (ys < SHAPE[0])
    img[ys[ok], xs[ok]] = 200


def box_of(cx, cy, r):
    """MOT box of a ring centred at 0-based (cx, cy)."""
    return (cx - r + 1, cy - r + 1, 2 * r + 1, 2 * r + 1)


def scene(objects, n_frames, *, seed=0, drop=()):
    """Images and proposals of rings: objects are functions frame -> (cx, cy, r) or None."""
    rng = np.random.default_rng(seed)
    images, fr, bx = {}, [], []
    for f in range(1, n_frames + 1):
        img = np.zeros(SHAPE, np.uint8)
        for k, obj in enumerate(objects):
            c = obj(f)
            if c is None:
                continue
            ring(img, *c, rng)
            if (f, k) not in drop:
                fr.append(f)
                bx.append(box_of(*c))
        images[f] = img
    props = Proposals(np.array(fr, np.int64), np.array(bx, float).reshape(-1, 4), np.full(len(fr), 0.9),
                      ("invariant",) * len(fr))
    return images, props


def hand_model(**params) -> TrackerModel:
    """A model whose Positive SVM accepts proposals scoring above half the maximum and whose
    association SVM links a proposal that the templates' flow lands on (FB, overlap, distance)."""
    w_off = np.zeros(14)
    w_off[ASSOCIATION_NAMES.index("fb_all")] = 1.0
    w_off[ASSOCIATION_NAMES.index("overlap")] = 1.0
    w_off[ASSOCIATION_NAMES.index("distance")] = 1.0
    w_off[ASSOCIATION_NAMES.index("height_ratio_last")] = 2.0
    return TrackerModel(np.array([0, 0, 0, 0, 1.0, 0]), -0.5, w_off, -3.2, (60.0, 60.0), 1.0,
                        TrackerParams(**params))


def run(images, props, n, **params):
    return MDPTracker(hand_model(**params)).track(images.__getitem__, n, props)


def test_area_change_is_relative_and_nan_below_two_areas():
    assert np.isnan(area_change([5.0]))
    assert area_change([100, 100, 100]) == 0
    assert area_change([100, 110, 100]) == pytest.approx(10 / (310 / 3))
    assert area_change([1, 1.1]) == pytest.approx(area_change([100, 110]))


def test_a_single_vertical_cylinder_gives_one_track_over_exactly_its_frames():
    images, props = scene([lambda f: (60 + f, 70, 10) if 4 <= f <= 17 else None], 22)
    res = run(images, props, 22)
    assert len(res.tracks) == 1
    t = res.tracks[0]
    assert t.frames.tolist() == list(range(4, 18))
    assert t.online.all() and t.orientation == "invariant"
    assert t.ended is not None and t.ended > 17
    assert ("Negative" in {s for _, _, s in res.states})
    # the boxes follow the ring
    assert np.abs(t.boxes[:, 0] - np.array([60 + f - 10 + 1 for f in range(4, 18)])).max() <= 1.0


def test_two_pipes_passing_close_keep_their_identities():
    a = lambda f: (40 + 4 * f, 60, 9)           # noqa: E731  left to right
    b = lambda f: (180 - 4 * f, 84, 9)          # noqa: E731  right to left, 24 px below
    images, props = scene([a, b], 30)
    res = run(images, props, 30)
    assert len(res.tracks) == 2
    for t in res.tracks:
        assert len(t.frames) == 30
        ys = t.boxes[:, 1] + (t.boxes[:, 3] - 1) / 2 - 1
        assert np.ptp(ys) < 3, "a track jumped to the other pipe"
    starts = sorted(t.boxes[0, 0] for t in res.tracks)
    assert starts[0] < 60 and starts[1] > 150


def test_a_sphere_is_rejected_by_the_area_rule():
    # a ball of radius 30 px cut by slices 10 px apart (0.3 m at 1 cm pixels and 0.1 m slices): its
    # ring grows and shrinks; beside it a pipe of the same radius
    def sphere(f):
        z = (f - 8.5) * 10.0
        return (140, 80, int(round(np.sqrt(30 ** 2 - z ** 2)))) if abs(z) < 30 else None
    pipe = lambda f: (45, 60, 30)  # noqa: E731
    images, props = scene([sphere, pipe], 16)
    res = run(images, props, 16, e1=0.1, min_frames=1)
    pipes = [t for t in res.tracks if t.boxes[0, 0] < 60]
    balls = [t for t in res.tracks if t.boxes[0, 0] >= 60]
    assert len(pipes) == 1 and pipes[0].frames.tolist() == list(range(1, 17))
    assert balls and max(int(t.online.sum()) for t in balls) <= 3, [t.frames.tolist() for t in balls]
    # without the rule the ball is one cylinder over all its frames
    res = run(images, props, 16, e1=10.0, min_frames=1)
    balls = [t for t in res.tracks if t.boxes[0, 0] >= 60]
    assert len(balls) == 1 and balls[0].frames.tolist() == list(range(6, 12))


def test_a_gap_shorter_than_T_is_bridged_by_association():
    obj = lambda f: None if f in (9, 10) else (50 + 2 * f, 70, 10)  # noqa: E731  no points in frames 9-10
    images, props = scene([obj], 20)
    res = run(images, props, 20, T=3)
    assert len(res.tracks) == 1
    t = res.tracks[0]
    assert t.frames.tolist() == list(range(1, 21))
    assert (~t.online).sum() == 2 and not t.online[8] and not t.online[9]
    st = {(f, s) for f, _, s in res.states}
    assert (9, "Offline") in st and (11, "Online") in st
    # the same gap longer than T ends the track
    res2 = run(images, props, 20, T=1)
    assert len(res2.tracks) == 2 and res2.tracks[0].frames[-1] == 8


def test_features_have_the_documented_sizes_and_ranges():
    images, props = scene([lambda f: (60 + f, 70, 10)], 6)
    lk = TemplateTracker()
    cur = lk.prepare(images[5])
    tmpl = [(lk.prepare(images[k]), box_of(60 + k, 70, 10)) for k in (2, 3)]
    cand = np.array([box_of(65, 70, 10), box_of(150, 120, 10)], float)
    f = association_features(lk, tmpl, cur, cand, np.array([0.9, 0.9]), np.array([False, True]),
                             last_box=np.array(box_of(63, 70, 10), float), predicted_centre=np.array([65.0, 70.0]),
                             variant=False, max_score=1.0)
    assert f.shape == (2, 14)
    assert f[0, 10] > 0.7 and f[1, 10] == 0.0            # overlap of the predicted boxes
    assert f[0, 0] > f[1, 0]                              # FB similarity
    assert f[0, 13] == 0 and f[1, 13] == 1                # label difference
    assert f[0, 12] > 0.9 > f[1, 12]                      # distance after motion prediction
    v = positive_features(cand, np.array([0.5, 1.0]), np.array([False, True]), image_size=(220, 160),
                          max_size=(21.0, 21.0), max_score=1.0)
    assert v.shape == (2, 6) and v[1, 5] == 1 and v[0, 4] == 0.5 and v[0, 2] == 1.0


def test_a_lost_strip_is_linked_along_its_line_but_not_across_to_the_next_pipe_of_a_rack():
    from slicetrack.detection.mdp import _Target

    # a rack pipe's strip, 1585 x 11 px (last seen at frame 57); in frame 58 its own strip again,
    # shifted along its length, and the strip of the pipe 1.58 m across (a box of the same size,
    # well inside the distance gate of 3 lengths)
    t = _Target(1, 57, np.array([147.0, 631, 1585, 11]), 0.99, True, 10)
    boxes = np.array([[260.0, 633, 1500, 9],       # the same pipe, along its line
                      [84.0, 789, 1728, 10],       # the next pipe across
                      [150.0, 647, 1600, 12]])     # a box beside it, 16 px across: more than 11 + 2
    def gated(target, boxes, **params):
        return MDPTracker(hand_model(**params))._gate(target, 58, boxes).tolist()

    assert gated(t, boxes) == [0]
    assert gated(t, boxes, gate_across=0) == [0, 1, 2]
    assert gated(t, boxes, gate_across=2) == [0, 2]
    # a ring (not elongated) keeps the distance gate only
    ring_t = _Target(2, 57, np.array([100.0, 100, 40, 36]), 0.99, True, 10)
    near = np.array([[110.0, 130, 40, 36], [100.0, 100, 40, 38]])
    assert gated(ring_t, near) == [0, 1]
    with pytest.raises(ParameterError, match="gate_across"):
        TrackerParams(gate_across=-1)
