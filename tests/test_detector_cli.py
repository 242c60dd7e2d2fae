"""``slicetrack train detector``, ``proposals`` and ``evaluate proposals`` on a small synthetic plant,
through the command line: determinism of training, the det/ files, and one-line errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from slicetrack.cli import main
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.errors import ParameterError
from slicetrack.evaluation.proposals import evaluate_sequence, sequence_truth


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "slicetrack.cli", *args], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("det")
    assert main(["synth", "scene", "--preset", "small", "--seed", "3", "-o", str(d / "scene"), "-q"]) == 0
    assert main(["synth", "sequence", str(d / "scene"), "-o", str(d / "seq"), "--interval", "0.25", "-q"]) == 0
    assert main(["synth", "patches", "--cylinders", "8", "--per-cylinder", "10", "--seed", "1",
                 "-o", str(d / "patches"), "-q"]) == 0
    assert main(["train", "detector", "--patches", str(d / "patches"), "--sequences", str(d / "seq"),
                 "-o", str(d / "model"), "-q"]) == 0
    return d


def test_training_is_deterministic_and_records_its_provenance(data, tmp_path):
    assert main(["train", "detector", "--patches", str(data / "patches"), "--sequences", str(data / "seq"),
                 "-o", str(tmp_path / "again"), "-q"]) == 0
    a = np.load(data / "model" / "detector" / "arrays.npz")
    b = np.load(tmp_path / "again" / "detector" / "arrays.npz")
    assert sorted(a.files) == sorted(b.files) and len(a.files) > 5
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    da = json.loads((data / "model" / "detector" / "model.json").read_text())
    db = json.loads((tmp_path / "again" / "detector" / "model.json").read_text())
    assert da["params"] == db["params"]
    assert da["params"]["verifier"]["n_features"] > 100 and any(k.startswith("verifier.") for k in a.files)
    prov = da["provenance"]
    assert prov["seed"] == 0 and prov["examples"]["positives"] > 50 and prov["held_out_frames"] > 0
    v = prov["validation"]
    assert 0 <= v["recall"] <= 1 and v["false_per_frame"] <= 1.6 and len(v["curve"]["recall"]) > 5
    # the verifier's per size band thresholds: stored, and no worse on the held-back slices than
    # the one threshold at the same budget of false proposals
    bands = v["bands"]
    assert bands["edges"] == [10.0, 30.0, 100.0] and len(bands["thresholds"]) == 4
    assert da["params"]["thresholds"]["verifier_bands"] == bands["thresholds"]
    assert sum(bands["false"]) <= bands["allowed_false"]
    assert sum(bands["hits"]) >= sum(bands["single_hits"])
    assert da["params"]["thresholds"]["verifier"] == bands["single_threshold"]
    assert json.loads((data / "model" / "model.json").read_text())["parts"]["detector"] == "detector"


def test_verifier_sequences_train_the_last_stage_only(data, tmp_path):
    assert main(["synth", "scene", "--preset", "small", "--seed", "4", "-o", str(tmp_path / "scene"), "-q"]) == 0
    assert main(["synth", "sequence", str(tmp_path / "scene"), "-o", str(tmp_path / "seq"), "--interval", "0.25",
                 "-q"]) == 0
    assert main(["train", "detector", "--patches", str(data / "patches"), "--sequences", str(data / "seq"),
                 "--verifier-sequences", f"{tmp_path / 'seq'}:2", "-o", str(tmp_path / "more"), "-q"]) == 0
    a = np.load(data / "model" / "detector" / "arrays.npz")
    b = np.load(tmp_path / "more" / "detector" / "arrays.npz")
    for k in a.files:
        if k.startswith(("parts.", "ferns.", "orientation")):        # the earlier stages: the same
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert any(a[k].shape != b[k].shape or not np.array_equal(a[k], b[k]) for k in a.files if k.startswith("verifier."))
    pa = json.loads((data / "model" / "detector" / "model.json").read_text())
    pb = json.loads((tmp_path / "more" / "detector" / "model.json").read_text())
    for k in ("occupancy_min", "occupancy_max", "root", "parts", "ferns"):
        assert pa["params"]["thresholds"][k] == pb["params"]["thresholds"][k], k
    assert pb["params"]["extend_arcs"] is True
    prov_a, prov_b = pa["provenance"], pb["provenance"]
    assert prov_a["verifier_sequences"] == []
    assert [s["frame_step"] for s in prov_b["verifier_sequences"]] == [2]
    assert prov_b["examples"]["verifier_positives"] > prov_a["examples"]["verifier_positives"]
    assert prov_b["held_out_frames"] > prov_a["held_out_frames"]
    assert prov_b["validation"]["frames"] == prov_b["held_out_frames"]


def test_proposals_write_det_files_that_find_the_cylinders(data, tmp_path):
    seq = tmp_path / "seq"
    shutil.copytree(data / "seq", seq)
    p = run("proposals", str(seq), "--model", str(data / "model"), "-q")
    assert p.returncode == 0, p.stderr
    assert "fern ensemble" in p.stdout and "verifier" in p.stdout and "after NMS" in p.stdout
    assert "strip candidates" in p.stdout and "rings found" in p.stdout and "proposals" in p.stdout
    folder = SequenceFolder(seq)
    det, props = folder.read_det(), folder.read_proposals()
    assert len(det) == len(props) > 0
    np.testing.assert_array_equal(det.frame, props.frame)
    np.testing.assert_allclose(det.boxes, props.boxes, atol=1e-6)
    assert set(props.orientation) <= {"invariant", "variant"}
    assert (props.boxes[:, 0] >= 1).all() and (props.boxes[:, 0] + props.boxes[:, 2] - 1 <= folder.info.width).all()
    ev = evaluate_sequence(sequence_truth(folder), props, frames=list(range(1, folder.frames + 1)))
    figures = ev.at()
    # a model trained on this one small plant finds most of its large cylinders' ingredients
    assert figures["radius_bands"]["0.3-inf"]["recall"] >= 0.6, figures
    assert figures["recall"] >= 0.35, figures
    # evaluating the written file and running the model agree at the model's threshold
    e = run("evaluate", "proposals", str(seq), "-q")
    assert e.returncode == 0, e.stderr
    assert f"{figures['false_per_frame']} false proposals per frame" in e.stdout
    assert (seq / "eval" / "proposals-pr.png").stat().st_size > 10_000
    m = run("evaluate", "proposals", str(seq), "--model", str(data / "model"), "--plot", str(tmp_path / "pr.png"), "-q")
    assert m.returncode == 0, m.stderr
    assert "root filter" in m.stdout and (tmp_path / "pr.png").exists()


def _expect_error(args, *words):
    p = run(*args)
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_bad_models_and_inputs_fail_in_one_line(data, tmp_path):
    model = tmp_path / "model"
    shutil.copytree(data / "model", model)
    doc_path = model / "detector" / "model.json"
    doc = json.loads(doc_path.read_text())
    doc["format_version"] = 99
    doc_path.write_text(json.dumps(doc))
    _expect_error(["proposals", str(data / "seq"), "--model", str(model)], "format version 99")
    shutil.copytree(data / "model", tmp_path / "m2")
    (tmp_path / "m2" / "detector" / "arrays.npz").unlink()
    _expect_error(["proposals", str(data / "seq"), "--model", str(tmp_path / "m2")], "arrays.npz", "no such file")
    shutil.copytree(data / "model", tmp_path / "m3")
    (tmp_path / "m3" / "detector" / "arrays.npz").write_bytes(b"PK\x03\x04 not really a zip")
    _expect_error(["proposals", str(data / "seq"), "--model", str(tmp_path / "m3")], "arrays.npz", "corrupt")
    # a sequence without its images
    seq = tmp_path / "seq"
    shutil.copytree(data / "seq", seq)
    for p in list((seq / "img1").glob("*.png"))[:3]:
        p.unlink()
    _expect_error(["proposals", str(seq), "--model", str(data / "model")], "images missing")
    # a sequence rendered at another pixel size than the model's
    coarse = tmp_path / "coarse"
    assert main(["synth", "sequence", str(data / "scene"), "-o", str(coarse), "--interval", "1.0", "--pixel", "0.02",
                 "-q"]) == 0
    _expect_error(["proposals", str(coarse), "--model", str(data / "model")], "0.02 m pixels")
    # patches rendered at another pixel size than the sequences
    patches = tmp_path / "patches2"
    assert main(["synth", "patches", "--cylinders", "2", "--per-cylinder", "2", "--pixel", "0.02",
                 "-o", str(patches), "-q"]) == 0
    _expect_error(["train", "detector", "--patches", str(patches), "--sequences", str(data / "seq"),
                   "-o", str(tmp_path / "never")], "different pixel sizes")
    assert not (tmp_path / "never").exists()
    _expect_error(["evaluate", "proposals", str(coarse)], "no gt/gt.txt" if not (coarse / "gt").exists() else "no proposals")


def test_the_shipped_model_is_used_when_none_is_named(data, tmp_path):
    from slicetrack.detection.detector_files import load_detector
    from slicetrack.detection.proposals import default_model_dir

    detector, doc = load_detector(default_model_dir())
    assert detector.verifier is not None and doc["provenance"]["seed"] == 0
    assert doc["params"]["pixel"] == 0.01
    seq = tmp_path / "seq"
    shutil.copytree(data / "seq", seq)
    p = run("proposals", str(seq), "-q")
    assert p.returncode == 0, p.stderr
    assert len(SequenceFolder(seq).read_proposals()) > 0


def test_the_plane_box_is_a_detection_option_and_training_places_windows_everywhere(data):
    from slicetrack.detection.proposals import sequence_detector
    from slicetrack.detection.windows import PLANE_BOX

    folder = SequenceFolder(data / "seq")
    pixel = json.loads((data / "seq" / "slices.json").read_text())["pixel"]
    trained, _ = sequence_detector(folder, data / "model")
    assert trained.windows.plane == 0                          # as the training placed them
    on, _ = sequence_detector(folder, data / "model", plane=PLANE_BOX)
    assert on.windows.plane == round(PLANE_BOX / pixel) > 0
    assert on.windows == trained.windows.with_plane(PLANE_BOX, pixel)
    assert sequence_detector(folder, data / "model", plane=0.0)[0].windows == trained.windows
    p = run("proposals", str(data / "seq"), "--model", str(data / "model"), "--plane-box", "-1", "-q")
    assert p.returncode == 2 and "must be >= 0" in p.stderr, p.stderr
    with pytest.raises(ParameterError):
        trained.windows.with_plane(-1.0, pixel)


def test_faithful_training_is_the_papers_cascade(tmp_path, capsys, recorded_detector_training):
    """``--faithful`` hands the trainer the 7.1 windows, no verifier and no growing of arcs."""
    import slicetrack.trainer.detector as trainer
    from slicetrack.detection.windows import FAITHFUL_WINDOWS

    calls = recorded_detector_training
    for extra in ([], ["--faithful"]):
        assert main(["train", "detector", "--sequences", str(tmp_path / "s"), "-o", str(tmp_path / "m"), "-q",
                     *extra]) == 2
    assert "recorded" in capsys.readouterr().err
    ours, paper = calls
    assert ours["params"].verifier and ours["params"].extend_arcs and ours["windows"] is None
    assert not paper["params"].verifier and not paper["params"].extend_arcs and paper["windows"] == FAITHFUL_WINDOWS
    assert trainer.faithful(ours["params"]) == (paper["params"], FAITHFUL_WINDOWS)
    # the paper's NMS alone; ours drops boxes inside better ones too
    assert ours["params"].contained == 0.8 and paper["params"].contained == 0
    with pytest.raises(ParameterError, match="contained"):
        trainer.DetectorTrainingParams(contained=1.2)


def test_the_strip_stage_adds_variant_ingredients_and_fits_afterwards_the_same(data, tmp_path):
    """The trained model has a strip stage that finds variant ingredients the windows miss, and
    ``--strips-only`` on the cascade alone gives the same model as training it whole."""
    from slicetrack.detection.detector_files import load_detector, save_detector

    detector, doc = load_detector(data / "model")
    figures = doc["provenance"]["validation"]["strips"]
    assert detector.strips is not None and 0 < detector.thresholds.strips <= 1, figures
    assert detector.strips.context is not None and figures["context"], figures
    assert figures["examples"]["positives"] > 10 and figures["held_out"]["frames"] > 0
    folder = SequenceFolder(data / "seq")
    truth = sequence_truth(folder)
    frames = list(range(1, folder.frames + 1))

    def variant_hits(det) -> tuple[int, int]:
        from slicetrack.evaluation.proposals import match_frame

        hits = strips = 0
        for f in frames:
            d = det.detect(folder.read_image(f))
            t = truth.get(f)
            if t is None or not len(d.boxes):
                continue
            m = match_frame(t, d.boxes, d.scores)
            hits += int(((m.hit_score > -np.inf) & t.variant & (t.flags == 1)).sum())
            strips += int(((d.bands == -1) & (m.kind == 1)).sum())
        return hits, strips

    with_strips, strip_hits = variant_hits(detector)
    cascade = load_detector(data / "model")[0]
    cascade.strips = None
    without, none = variant_hits(cascade)
    assert strip_hits > 0 and none == 0
    assert with_strips > without, (with_strips, without)
    # the cascade alone, then its strip stage fitted afterwards: the model trained whole
    bare = tmp_path / "bare"
    shutil.copytree(data / "model", bare)
    save_detector(bare, cascade, pixel=doc["params"]["pixel"], render=doc["params"]["render"], provenance={})
    assert load_detector(bare)[0].strips is None
    p = run("train", "detector", "--strips-only", "--sequences", str(data / "seq"), "-o", str(bare), "-q")
    assert p.returncode == 0, p.stderr
    assert "strip stage fitted" in p.stdout and "with context trees" in p.stdout and "variant" in p.stdout
    a = np.load(data / "model" / "detector" / "arrays.npz")
    b = np.load(bare / "detector" / "arrays.npz")
    assert sorted(a.files) == sorted(b.files) and any(k.startswith("strips.") for k in a.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert json.loads((bare / "detector" / "model.json").read_text())["params"] == doc["params"]
    # fitted again on the model that has it: the stage it had is replaced, not built upon
    p = run("train", "detector", "--strips-only", "--sequences", str(data / "seq"), "-o", str(bare), "-q")
    assert p.returncode == 0, p.stderr
    c = np.load(bare / "detector" / "arrays.npz")
    for k in a.files:
        np.testing.assert_array_equal(a[k], c[k], err_msg=k)
    # with the flange collars' cuts: the option is stored with the stage, and the cascade and rings stay
    p = run("train", "detector", "--strips-only", "--strip-flanges", "--sequences", str(data / "seq"), "-o",
            str(bare), "-q")
    assert p.returncode == 0, p.stderr
    flanged, fdoc = load_detector(bare)
    assert flanged.strips.params.split_at_flanges and not detector.strips.params.split_at_flanges
    assert fdoc["provenance"]["training"]["strip_flanges"] is True
    assert fdoc["params"]["rings"] == doc["params"]["rings"] is not None
    f = np.load(bare / "detector" / "arrays.npz")
    for k in a.files:
        if not k.startswith("strips"):
            np.testing.assert_array_equal(a[k], f[k], err_msg=k)
    _expect_error(["train", "detector", "--strips-only", "-o", str(bare)], "--sequences")
