"""The LK template tracker on slices of a moving ring, and losing it where the cylinder ends."""

from __future__ import annotations

import numpy as np

from slicetrack.detection.template_tracker import TemplateTracker


def ring_image(cx: float, cy: float, r: float, *, shape=(200, 300), seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros(shape, np.uint8)
    phi = rng.uniform(0, 2 * np.pi, int(2 * np.pi * r * 3))
    xs = np.round(cx + r * np.cos(phi)).astype(int)
    ys = np.round(cy + r * np.sin(phi)).astype(int)
    ok = (xs >= 0) & (xs < shape[1]) & (ys >= 0) & (ys < shape[0])
    img[ys[ok], xs[ok]] = 200
    return img


def test_follows_an_oblique_pipe_and_stops_at_its_end():
    # an oblique pipe: its ring drifts 2 px right and 1 px down per slice, for 15 slices
    frames = {k: ring_image(80 + 2 * k, 60 + k, 12, seed=k) if k <= 15 else np.zeros((200, 300), np.uint8)
              for k in range(1, 30)}
    tracker = TemplateTracker()
    start = (80 + 2 - 12 + 1, 60 + 1 - 12 + 1, 25, 25)   # MOT box of frame 1's ring
    boxes, reason = tracker.propagate(frames.__getitem__, start, 1, last=29)
    assert [f for f, _ in boxes] == list(range(2, 16))
    assert "empty" in reason
    for f, (l, t, w, h) in boxes:
        cx, cy = l - 1 + (w - 1) / 2, t - 1 + (h - 1) / 2
        assert abs(cx - (80 + 2 * f)) < 2.0 and abs(cy - (60 + f)) < 2.0, (f, cx, cy)
        assert 20 < w < 31


def test_backward_propagation():
    frames = {k: ring_image(150 - 3 * k, 100, 8, seed=k) for k in range(1, 11)}
    boxes, reason = TemplateTracker().propagate(frames.__getitem__, (150 - 30 - 8 + 1, 100 - 8 + 1, 17, 17), 10,
                                                direction=-1, last=1)
    assert [f for f, _ in boxes] == list(range(9, 0, -1)) and reason == "reached the end"
    l, t, w, h = boxes[-1][1]
    assert abs(l - 1 + (w - 1) / 2 - 147) < 2


def test_a_jump_is_lost_not_followed():
    a = ring_image(50, 50, 10)
    b = ring_image(250, 150, 10)      # nothing near the old box
    step = TemplateTracker().step(a, b, (41, 41, 21, 21))
    assert not step.ok and step.reason.startswith("lost")
