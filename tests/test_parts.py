"""The part-based stage: trained on rings against everything else, its score peaks on a ring."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from slicetrack.detection.hog import CHANNELS, channels
from slicetrack.detection.model_files import read_part, write_part
from slicetrack.detection.parts import _LANES, PartLayout, PartModel, _responses
from slicetrack.detection.tiles import window_descriptors
from slicetrack.detection.windows import WindowParams, scan_windows
from slicetrack.geometry.boxes import iou_matrix


def scene(rng, n_rings=3, size=(160, 220)):
    img = np.zeros(size, np.uint8)
    boxes = []
    for _ in range(n_rings):
        r = rng.uniform(6, 16)
        cx, cy = rng.uniform(r + 4, size[1] - r - 4), rng.uniform(r + 4, size[0] - r - 4)
        phi = rng.uniform(0, 2 * np.pi, int(10 * r))
        img[np.round(cy + r * np.sin(phi)).astype(int), np.round(cx + r * np.cos(phi)).astype(int)] = 220
        boxes.append((round(cx - r) + 1, round(cy - r) + 1, round(2 * r) + 1, round(2 * r) + 1))
    for _ in range(2):                                   # strips and specks: the negatives a slice shows
        y = int(rng.uniform(5, size[0] - 5))
        img[y, int(rng.uniform(0, 60)):int(rng.uniform(100, 220))] = 180
    img[rng.integers(0, size[0], 40), rng.integers(0, size[1], 40)] = 120
    return img, np.asarray(boxes, float)


def training_set(rng, layout, n_images=30):
    roots, fines, labels = [], [], []
    for _ in range(n_images):
        img, truth = scene(rng)
        ch = channels(img)
        windows = scan_windows(img, WindowParams(min_size=8, aspects=(1.0,)))
        best = iou_matrix(windows, truth).max(axis=1)
        pos, neg = windows[best >= 0.7], windows[best < 0.3]
        neg = neg[rng.choice(len(neg), min(len(neg), 60), replace=False)]
        for ws, lab in ((pos, 1), (neg, 0)):
            if len(ws):
                r, f, _ = window_descriptors(ch, ws, layout, 15)
                roots.append(r)
                fines.append(f)
                labels.append(np.full(len(ws), lab))
    return np.concatenate(roots), np.concatenate(fines), np.concatenate(labels)


def test_part_score_peaks_on_a_ring(tmp_path):
    rng = np.random.default_rng(0)
    layout = PartLayout()
    root, fine, y = training_set(rng, layout)
    model = PartModel(layout=layout).fit(root, fine, y)
    assert model.parts_.shape == (5, 4, 4, root.shape[-1]) and (model.deformation_[:, 2:] > 0).all()
    hits = 0
    for _ in range(6):
        img, truth = scene(rng, n_rings=1)
        windows = scan_windows(img, WindowParams(min_size=8, aspects=(1.0,)))
        r, f, _ = window_descriptors(channels(img), windows, layout, 15)
        s = model.decision_function(r, f)
        best = windows[np.argmax(s)]
        hits += iou_matrix(best[None], truth)[0, 0] >= 0.6
    assert hits >= 5, hits
    # parts improve on the root filter alone
    held_root, held_fine, held_y = training_set(np.random.default_rng(9), layout, n_images=10)
    full = model.decision_function(held_root, held_fine)
    root_only = model.root_scores(held_root)
    auc = lambda s: (s[held_y == 1][:, None] > s[held_y == 0][None, :]).mean()  # noqa: E731
    assert auc(full) > 0.97 and auc(full) >= auc(root_only) - 0.01
    write_part(tmp_path / "p", kind="parts", version=1, params=model.get_params(), arrays=model.get_arrays())
    doc, arrays = read_part(tmp_path / "p", kind="parts", version=1)
    again = PartModel.from_arrays(doc["params"], arrays)
    np.testing.assert_array_equal(again.decision_function(held_root, held_fine), full)


@numba.njit
def _one_at_a_time(fine, filters, anchors, s, cost):
    """The plain loop the lanes replaced: one window, one dependent sum at a time."""
    n = fine.shape[0]
    P, ps, _, ch = filters.shape
    side = 2 * s + 1
    out = np.empty((n, P, side * side))
    for i in range(n):
        for m in range(P):
            for dy in range(side):
                for dx in range(side):
                    acc = 0.0
                    for a in range(ps):
                        for b in range(ps):
                            for k in range(ch):
                                acc += fine[i, anchors[m, 0] + dy + a, anchors[m, 1] + dx + b, k] * filters[m, a, b, k]
                    out[i, m, dy * side + dx] = acc - cost[m, dy * side + dx]
    return out


@pytest.mark.parametrize("n", [1, 7, 31, 32, 33, 61])
def test_part_responses_in_lanes_are_the_one_window_sums_bit_for_bit(n):
    rng = np.random.default_rng(n)
    layout = PartLayout()
    fr, fc = layout.fine
    s = layout.max_shift
    fine = rng.standard_normal((n, fr + 2 * s, fc + 2 * s, CHANNELS)).astype(np.float32)
    filters = rng.standard_normal((len(layout.parts), layout.part_size, layout.part_size, CHANNELS)).astype(np.float32)
    anchors = np.asarray(layout.parts, np.int64)
    cost = rng.random((len(layout.parts), (2 * s + 1) ** 2))
    got = _responses(fine, filters, anchors, s, cost, _LANES)
    assert np.array_equal(got, _one_at_a_time(fine, filters, anchors, s, cost))
    # and the responses are the correlations themselves
    blocks = np.stack([fine[:, r + dy:r + dy + 4, c + dx:c + dx + 4] for r, c in layout.parts
                       for dy in range(5) for dx in range(5)], axis=1).reshape(n, 5, 25, 4, 4, CHANNELS)
    want = np.einsum("npdabk,pabk->npd", blocks.astype(np.float64), filters.astype(np.float64)) - cost[None]
    assert np.allclose(got, want, atol=1e-4)
