"""The cascade end to end on procedural slices: fit, calibrate, mine hard negatives, save and load."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from slicetrack.detection.cascade import Thresholds
from slicetrack.detection.detector_files import load_detector, save_detector
from slicetrack.detection.parts import PartLayout
from slicetrack.detection.windows import WindowParams
from slicetrack.errors import ParameterError
from slicetrack.geometry.boxes import suppress_contained
from slicetrack.trainer.detector import DetectorTrainingParams, _calibrate, _fit, _mine, calibrate_final, validate
from slicetrack.trainer.examples import Examples, frame_examples, window_crop_features

WINDOWS = WindowParams(min_size=8, aspects=(1.0,), max_size=80)


def slice_image(rng, size=(150, 200)):
    """Rings (ingredients) among strips, boxes and specks (not)."""
    img = np.zeros(size, np.uint8)
    boxes = []
    for _ in range(3):
        r = rng.uniform(5, 14)
        cx, cy = rng.uniform(r + 4, size[1] - r - 4), rng.uniform(r + 4, size[0] - r - 4)
        phi = rng.uniform(0, 2 * np.pi, int(9 * r))
        xs, ys = np.round(cx + r * np.cos(phi)).astype(int), np.round(cy + r * np.sin(phi)).astype(int)
        img[ys, xs] = 220
        boxes.append((xs.min() + 1, ys.min() + 1, xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    for _ in range(2):
        y = int(rng.uniform(5, size[0] - 5))
        img[y, int(rng.uniform(0, 60)):int(rng.uniform(100, 200))] = 180
    x0, y0 = int(rng.uniform(10, 150)), int(rng.uniform(10, 100))
    img[y0, x0:x0 + 25] = img[y0 + 18, x0:x0 + 25] = img[y0:y0 + 19, x0] = img[y0:y0 + 19, x0 + 24] = 160
    img[rng.integers(0, size[0], 30), rng.integers(0, size[1], 30)] = 100
    b = np.asarray(boxes, float)
    return img, (b, np.ones(len(b)), np.zeros(len(b), bool))


def test_cascade_fit_calibrate_mine_save_load(tmp_path):
    rng = np.random.default_rng(0)
    layout = PartLayout()
    params = DetectorTrainingParams(negatives_per_frame=30)
    train = [slice_image(rng) for _ in range(16)]
    held = [slice_image(rng) for _ in range(6)]
    ex = Examples.join([frame_examples(img, tr, layout, WINDOWS, rng, negatives=30) for img, tr in train])
    det = _fit(ex, layout, params, WINDOWS)
    # loose thresholds, so the model before mining does accept things that are no ring
    provisional = replace(det.thresholds, root=det.thresholds.root - 1.5, parts=-2.0, ferns=0.05)
    det.thresholds = provisional
    before = validate(det, held)
    # hard negatives: what the cascade accepts on training slices that is no ring
    hard = []
    for img, tr in train:
        boxes = _mine(det, img, tr, 20)
        if len(boxes):
            r, f, fe, oc = window_crop_features(img, boxes, layout, context=WINDOWS.context)
            hard.append(Examples(r, f, fe, boxes, np.zeros(len(boxes), int), np.zeros(len(boxes), int), oc))
    assert hard
    mined = _fit(Examples.join([ex] + hard), layout, params, WINDOWS)
    mined.thresholds = provisional                    # the same thresholds: only the mining differs
    after = validate(mined, held)
    assert before["false_per_frame"] > 0 and after["false_per_frame"] < before["false_per_frame"], (before, after)
    mined.thresholds = _calibrate(mined, held, (0.99, 0.99, 0.98))
    t_ferns, figures = calibrate_final(mined, held, 1.0)
    mined.thresholds = replace(mined.thresholds, ferns=t_ferns)
    calibrated = validate(mined, held)
    assert calibrated["recall"] == figures["recall"] and calibrated["false_per_frame"] == figures["false_per_frame"]
    assert calibrated["recall"] >= 0.8 and calibrated["false_per_frame"] <= 1.0, calibrated
    after = calibrated
    assert set(after["stages"]) == {"placed", "windows", "occupancy", "edges", "root", "parts", "ferns", "nms"}
    st = after["stages"]
    assert st["placed"] >= st["windows"] >= st["occupancy"] >= st["edges"] >= st["root"] >= st["parts"] \
        >= st["ferns"] >= st["nms"]
    assert st["placed"] > 5 * st["nms"]
    # a saved model loads and gives identical scores (and keeps growing arcs)
    mined.extend = True
    save_detector(tmp_path / "model", mined, pixel=0.01, render={"mode": "log", "saturate": 16, "floor_level": 64},
                  provenance={"test": True})
    again, doc = load_detector(tmp_path / "model")
    a, b = mined.detect(held[0][0]), again.detect(held[0][0])
    np.testing.assert_array_equal(a.boxes, b.boxes)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert isinstance(again.thresholds, Thresholds) and doc["provenance"]["test"] is True
    assert again.extend and doc["params"]["extend_arcs"] is True
    # boxes inside better ones dropped after the last NMS: a subset of the proposals, none held by a
    # better one, and the share saved with the model; a model saved before it has it off
    assert again.thresholds.contained == 0
    loose = mined.with_thresholds(provisional)                       # many boxes, some inside others
    held_in = loose.with_thresholds(replace(provisional, contained=0.5))
    dropped = 0
    for img, _ in held:
        plain, fewer = loose.detect(img), held_in.detect(img)
        assert {tuple(b) for b in fewer.boxes.tolist()} <= {tuple(b) for b in plain.boxes.tolist()}
        keep = suppress_contained(plain.boxes, plain.scores, share=0.5)
        np.testing.assert_array_equal(fewer.boxes, plain.boxes[keep])
        np.testing.assert_array_equal(fewer.scores, plain.scores[keep])
        assert fewer.stages["merged"] == len(plain.boxes) and fewer.stages["proposals"] == len(fewer.boxes)
        dropped += len(plain.boxes) - len(fewer.boxes)
    assert dropped > 0
    save_detector(tmp_path / "held", held_in, pixel=0.01, render={"mode": "log", "saturate": 16, "floor_level": 64},
                  provenance={})
    assert load_detector(tmp_path / "held")[0].thresholds.contained == 0.5
    with pytest.raises(ParameterError, match="contained"):
        Thresholds(contained=1.5)


def _vessel_slice():
    """A large ring whose near side is dense and far side sparse (a vessel scanned from one side),
    and a strip; with the box of all the ring's points (the gt's rule) and of its dense side."""
    img = np.zeros((300, 400), np.uint8)
    def box(ys, xs):
        return np.array([xs.min() + 1, ys.min() + 1, xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)

    near = np.linspace(-1.2, 1.2, 400)                               # the dense side, facing the scanner
    far = np.linspace(1.3, 2 * np.pi - 1.3, 40)                      # the sparse rest
    out = []
    for a in (near, far):
        ys, xs = np.round(150 + 100 * np.sin(a)).astype(int), np.round(200 + 100 * np.cos(a)).astype(int)
        img[ys, xs] = 200
        out.append((ys, xs))
    img[20, 20:380] = 150
    dense = box(*out[0])
    whole = box(np.r_[out[0][0], out[1][0]], np.r_[out[0][1], out[1][1]])
    return img, whole, dense


def test_extending_arcs_grows_a_proposal_to_the_whole_ring():
    from slicetrack.detection.cascade import CascadeDetector
    from slicetrack.geometry.boxes import iou_matrix

    img, whole, dense = _vessel_slice()
    strip = np.array([20.0, 20.0, 361.0, 1.0])
    half_whole = np.array([150.0, 50.0, 151.0, 201.0])               # a worse window over both halves
    s = {"windows": np.stack([dense, strip, half_whole]), "root": np.zeros(3), "parts": np.ones(3),
         "ferns": np.array([0.9, 0.8, 0.7]), "verifier": np.full(3, np.nan), "variant": np.zeros(3),
         "scanned": 3, "occupied": 3, "image": img}
    thresholds = Thresholds(root=-1.0, parts=0.0, ferns=0.5, nms_iou=0.4)
    plain = CascadeDetector(None, None, np.zeros(3), thresholds=thresholds).decide(s)
    grown = CascadeDetector(None, None, np.zeros(3), thresholds=thresholds, extend=True).decide(s)
    assert iou_matrix(whole[None], dense[None])[0, 0] < 0.5               # the dense side alone misses the gt
    assert len(plain.boxes) == 3 and plain.boxes[0].tolist() == dense.tolist()
    # the ring is grown to all its points; the strip is no arc and stays; the window over both
    # halves now overlaps the grown ring and is suppressed
    assert len(grown.boxes) == 2 and grown.stages["nms"] == 2
    np.testing.assert_allclose(grown.boxes[0], whole, atol=1)
    assert grown.boxes[1].tolist() == strip.tolist()
    np.testing.assert_allclose(grown.scores, [0.9, 0.8], atol=1e-3)     # the fern posterior (+ a tie-break)
    # thresholds still cut the proposals of a lower floor (the evaluation's sweep relies on it)
    high = CascadeDetector(None, None, np.zeros(3), thresholds=replace(thresholds, ferns=0.85), extend=True)
    assert high.decide(s).boxes.tolist() == grown.boxes[:1].tolist()
