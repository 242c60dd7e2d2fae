"""``slicetrack train tracker`` on a small synthetic plant: the model files, their provenance, the
learned thresholds, determinism, and tracking with the trained model finds the plant's ingredients."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from slicetrack.cli import main
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.detection.tracker_files import load_tracker
from slicetrack.detection.tracking import track_sequence
from slicetrack.errors import ModelError
from slicetrack.evaluation.tracks import evaluate_sequence_tracks
from slicetrack.trainer.tracker import TrackerTrainingParams, TrainingSequence, train_tracker


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("trk")
    assert main(["synth", "scene", "--preset", "small", "--seed", "3", "-o", str(d / "scene"), "-q"]) == 0
    assert main(["synth", "sequence", str(d / "scene"), "-o", str(d / "seq"), "-q"]) == 0
    assert main(["train", "tracker", "--sequences", str(d / "seq"), "-o", str(d / "model"), "-q"]) == 0
    return d


def test_the_model_has_both_parts_and_its_provenance(data):
    index = json.loads((data / "model" / "model.json").read_text())
    assert index["parts"] == {"detector": "detector", "tracker": "tracker"}
    assert (data / "model" / "detector" / "arrays.npz").exists()        # the detector that made the proposals
    doc = json.loads((data / "model" / "tracker" / "model.json").read_text())
    prov = doc["provenance"]
    th = prov["thresholds"]
    assert 1 <= th["e0"] <= 10 and th["e1"] >= 0.1 and th["T"] >= 1 and th["K"] == 10
    assert set(prov["how"]) == {"e0", "e1", "e2", "T"}
    assert prov["positive_examples"]["positive"] > 20 and prov["positive_examples"]["negative"] >= 1
    assert prov["offline_examples"]["bootstrap"] > 20 and 1 <= len(prov["passes"]) <= 2
    model, _ = load_tracker(data / "model")
    assert model.params.e0 == th["e0"] and model.params.T == th["T"]


def test_training_is_deterministic(data):
    folder = SequenceFolder(data / "seq")
    seq = TrainingSequence(folder, folder.read_proposals())
    a, _ = train_tracker([seq], params=TrackerTrainingParams(seed=0))
    b, _ = train_tracker([seq], params=TrackerTrainingParams(seed=0))
    np.testing.assert_array_equal(a.positive_w, b.positive_w)
    np.testing.assert_array_equal(a.offline_w, b.offline_w)
    assert a.positive_b == b.positive_b and a.offline_b == b.offline_b and a.params == b.params
    saved, _ = load_tracker(data / "model")
    np.testing.assert_allclose(saved.offline_w, a.offline_w)


def test_the_trained_tracker_follows_the_invariant_ingredients(data, tmp_path):
    seq = tmp_path / "seq"
    shutil.copytree(data / "seq", seq)
    model, _ = load_tracker(data / "model")
    res = track_sequence(SequenceFolder(seq), model)
    assert res.tracks and (seq / "results" / "states.csv").exists()
    m = evaluate_sequence_tracks(seq)
    inv = {o.orientation: o for o in m.by_orientation}["invariant"]
    assert inv.recall > 0.6, m.by_orientation
    assert m.idf1 > 0.3 and m.id_switches <= len(res.tracks)


def test_bad_tracker_models_fail_clearly(data, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(data / "model", bad)
    doc = json.loads((bad / "tracker" / "model.json").read_text())
    doc["format_version"] = 99
    (bad / "tracker" / "model.json").write_text(json.dumps(doc))
    with pytest.raises(ModelError, match="format version 99"):
        load_tracker(bad)
    with np.load(data / "model" / "tracker" / "arrays.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["offline_w"] = arrays["offline_w"][:5]
    shutil.copytree(data / "model", tmp_path / "short")
    np.savez(tmp_path / "short" / "tracker" / "arrays.npz", **arrays)
    with pytest.raises(ModelError, match="arrays.npz"):
        load_tracker(tmp_path / "short")


def test_the_positive_stage_accepts_the_true_proposals_of_every_size():
    # a Positive SVM that learnt "big is false": the one threshold for all sizes would turn every
    # big true proposal away (vessels never start a track); calibrated per size band it keeps them
    from slicetrack.trainer.tracker import POSITIVE_BAND_MIN, _calibrate_positive

    rng = np.random.default_rng(0)
    max_size = (400.0, 400.0)
    n_small, n_big = 400, POSITIVE_BAND_MIN + 10
    side = np.r_[rng.uniform(8, 60, n_small), rng.uniform(300, 390, n_big), rng.uniform(8, 390, 200)]
    x = np.zeros((len(side), 6))
    x[:, 2] = x[:, 3] = side / max_size[0]
    x[:, 4] = np.r_[rng.uniform(0.9, 1.0, n_small + n_big), rng.uniform(0.3, 0.9, 200)]
    y = np.r_[np.ones(n_small + n_big, int), -np.ones(200, int)]
    w, b = np.array([0.0, 0.0, -2.0, -2.0, 10.0, 0.0]), -8.0
    big = (y == 1) & (side >= 256)
    ws, bs, _ = _calibrate_positive(w, b, x, y, 0.95)                     # one band: all sizes together
    wb, bb, shifts = _calibrate_positive(w, b, x, y, 0.95, max_size)       # per size band
    assert np.mean(x[big] @ ws + bs > 0) < 0.5
    # (the 5 % quantile of 30 scores: 28 of them above it)
    assert np.mean(x[big] @ wb + bb > 0) >= 0.9 and np.mean(x[y == 1] @ wb + bb > 0) >= 0.95
    assert shifts["invariant"] > 0 and bb >= bs
