"""The "every step from the GUI" dialogs (pytest-qt, offscreen): each runs its job to the end on
small data and writes what the command line would, and each can be cancelled mid-run.

Data are kept tiny for speed: a small synthetic plant at 0.3 of its point density (210 k points),
its z sequence, and a patch folder of 3 cylinders. The detector is trained without its verifier
stage (the boosted-trees fit alone takes ~30 s on this machine); the tracker with the shipped
detector. Screenshots of each dialog after a run go to /tmp/dialogs/.
"""

from __future__ import annotations

import csv
import json
import shutil
import tempfile
from pathlib import Path

import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")
from PySide6.QtCore import Qt  # noqa: E402

from slicetrack.app.job_panel import JobCancelled, JobPanel, cancellable, stage_label  # noqa: E402
from slicetrack.app.run_dialogs import DetectDialog, SynthDialog, TrainDialog, axis_stages  # noqa: E402
from slicetrack.cli import main  # noqa: E402
from slicetrack.datasets.sequence import SequenceFolder  # noqa: E402

SHOTS = Path(tempfile.gettempdir()) / "slicetrack-dialogs"   # screenshots to look at, not checked


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("dialogs")
    assert main(["synth", "scene", "--preset", "small", "--seed", "3", "--density", "0.3",
                 "-o", str(d / "scene"), "-q"]) == 0
    assert main(["synth", "sequence", str(d / "scene"), "-o", str(d / "seq"), "-q"]) == 0
    assert main(["synth", "sequence", str(d / "scene"), "-o", str(d / "seq25"), "--interval", "0.25", "-q"]) == 0
    assert main(["synth", "patches", "--cylinders", "3", "--per-cylinder", "5", "--seed", "1",
                 "-o", str(d / "patches"), "-q"]) == 0
    return d


def _finish(qtbot, dlg, *, timeout: int = 300_000) -> list[str]:
    """Press Run and wait for the outputReady(path) signal; the emitted paths. The timeout guards
    against a hang, not the speed: a detection on the small plant took over 60 s on 2 shared cores."""
    got: list[str] = []
    dlg.outputReady.connect(got.append)
    with qtbot.waitSignal(dlg.panel.ended, timeout=timeout) as blocker:
        assert dlg.run() is not None, dlg.panel.message
    assert blocker.args == ["finished"], dlg.panel.message
    assert dlg.panel.state == "finished"
    qtbot.waitUntil(lambda: len(got) == 1, timeout=2000)
    return got


def _shot(dlg, name: str) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    dlg.resize(dlg.sizeHint().expandedTo(dlg.minimumSizeHint()))
    dlg.panel.plot_area and dlg.panel.plot_area.redraw()
    assert dlg.grab().save(str(SHOTS / f"{name}.png"))


def _cancel_at_first_report(qtbot, dlg) -> tuple[object, list[str]]:
    """Run, cancel at the first progress report the job makes after it started, wait for the end."""
    got: list[str] = []
    dlg.outputReady.connect(got.append)
    seen: list[str] = []
    job = dlg.run()
    assert job is not None, dlg.panel.message

    def first(stage, done, total):     # runs on the worker thread, inside the report
        seen.append(stage)
        job.cancel()

    job.signals.progress.connect(first, Qt.ConnectionType.DirectConnection)
    qtbot.waitUntil(lambda: dlg.panel.state != "running", timeout=60_000)
    assert job.done.wait(10)
    assert seen, "the job made no progress report after it started"
    assert dlg.panel.state == "cancelled", dlg.panel.message
    assert "cancelled" in dlg.panel.message and not got
    assert dlg.run_button.isEnabled()
    return job, seen


# ---------------------------------------------------------------------- the panel on its own
def test_the_panel_shows_stages_and_reports_a_cancel_not_a_failure(qtbot):
    panel = JobPanel(plots=True, what="testing")
    qtbot.addWidget(panel)

    def work(progress, should_stop, plot):
        for k in range(3):
            progress("fill", k + 1, 3)
            plot.point("live", "y = k^2", k, k * k)
        progress("proposals", 1, 2)
        return 42

    with qtbot.waitSignal(panel.succeeded, timeout=10_000) as blocker:
        panel.start(work)
    assert blocker.args == [42] and panel.state == "finished" and panel.result == 42
    assert list(panel.stages) == ["fill", "proposals"]
    assert panel.stages["fill"].label.text() == "slicing" and panel.stages["fill"].count.text() == "3 / 3"
    qtbot.waitUntil(lambda: bool(panel.plot_area.data.get("live", {}).get("series")), timeout=2000)
    assert panel.plot_area.data["live"]["series"]["y = k^2"]["y"] == [0, 1, 4]

    def forever(progress, should_stop, plot):
        k = 0
        while True:                        # only the wrapped progress callback can stop it
            progress("loop", k, 10**9)
            k += 1

    failed: list[str] = []
    panel.failed.connect(failed.append)
    with qtbot.waitSignal(panel.cancelled, timeout=10_000):
        job = panel.start(forever)
        qtbot.waitUntil(lambda: "loop" in panel.stages, timeout=5000)
        panel.cancel_button.click()
    assert job.done.wait(5) and panel.state == "cancelled" and not failed

    def broken(progress, should_stop, plot):
        raise ValueError("bad input: x")

    with qtbot.waitSignal(panel.failed, timeout=10_000) as blocker:
        panel.start(broken)
    assert blocker.args == ["bad input: x"] and panel.state == "failed" and "bad input: x" in panel.message


def test_the_progress_wrapper_and_stage_names():
    calls = []
    stop = [False]
    report = cancellable(lambda *a: calls.append(a), lambda: stop[0], what="w")
    report("fill", 1, 2)
    stop[0] = True
    with pytest.raises(JobCancelled, match="w: cancelled during slicing"):
        report("fill", 2, 2)
    assert calls == [("fill", 1, 2)]
    assert stage_label("seq-x: fill") == "seq-x: slicing" and stage_label("mining 1") == "mining 1"
    seen = []
    named = axis_stages(lambda s, d, t: seen.append(s), ["z", "x"])
    for s in ("fill", "write", "proposals", "tracking", "recovery", "fill", "proposals"):
        named(s, 0, 1)
    assert seen == ["seq-z: fill", "seq-z: write", "seq-z: proposals", "seq-z: tracking", "seq-z: recovery",
                    "seq-x: fill", "seq-x: proposals"]


# ---------------------------------------------------------------------- synth
def test_synth_scene_writes_the_truth_and_shows_its_preview(qtbot, tmp_path):
    dlg = SynthDialog(base_dir=tmp_path)
    qtbot.addWidget(dlg)
    dlg.set_mode("scene")
    dlg.scene_density.setValue(0.3)
    dlg.scene_seed.setValue(5)
    dlg.scene_noise.setValue(2.0)
    got = _finish(qtbot, dlg)
    out = tmp_path / "scene"
    assert got == [str(out)]
    doc = json.loads((out / "scene.json").read_text())
    assert doc["preset"] == "small" and doc["seed"] == 5 and doc["noise_percent"] == 2.0
    assert len(doc["cylinders"]) >= 10 and all(c["id"] > 0 and c["kind"] for c in doc["cylinders"])
    assert (out / "cloud.ply").stat().st_size > 1e6 and (out / "preview.png").exists()
    assert "scan" in dlg.panel.stages and not dlg.preview.pixmap().isNull()
    assert f"{len(doc['cylinders'])} truth cylinders" in dlg.panel.message
    _shot(dlg, "synth_scene")


def test_synth_patches_write_the_index_and_show_a_grid(qtbot, tmp_path):
    dlg = SynthDialog(base_dir=tmp_path)
    qtbot.addWidget(dlg)
    dlg.set_mode("patches")
    dlg.patches_cylinders.setValue(3)
    dlg.patches_per_cylinder.setValue(4)
    dlg.patches_negatives.setValue(0.5)
    got = _finish(qtbot, dlg)
    out = tmp_path / "patches"
    assert got == [str(out)]
    with open(out / "index.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    meta = json.loads((out / "patches.json").read_text())
    assert len(rows) == meta["patches"] and meta["cylinders"] == 3 and meta["per_cylinder"] == 4
    positives = [r for r in rows if r["label"] != "negative"]
    assert 0 < len(positives) <= 12 and len(rows) - len(positives) == round(0.5 * len(positives))
    assert all((out / "img" / r["file"]).exists() for r in rows)
    assert list(dlg.panel.stages) == ["cylinders", "negatives"] and not dlg.preview.pixmap().isNull()
    _shot(dlg, "synth_patches")


def test_synth_sequence_writes_gt_and_shows_the_first_slice(qtbot, data, tmp_path):
    dlg = SynthDialog(base_dir=tmp_path, scene=data / "scene")
    qtbot.addWidget(dlg)
    dlg.set_mode("sequence")
    dlg.seq_out.setText(str(tmp_path / "seq"))
    dlg.seq_interval.setValue(0.2)
    got = _finish(qtbot, dlg)
    assert got == [str(tmp_path / "seq")]
    seq = SequenceFolder(tmp_path / "seq")
    assert seq.has_gt() and len(seq.read_gt()) > 10 and seq.slices_json()["interval"] == pytest.approx(0.2)
    assert {"fill", "truth"} <= set(dlg.panel.stages) and not dlg.preview.pixmap().isNull()
    assert "tracks" in dlg.panel.message
    _shot(dlg, "synth_sequence")


def test_synth_can_be_cancelled(qtbot, tmp_path):
    dlg = SynthDialog(base_dir=tmp_path)
    qtbot.addWidget(dlg)
    dlg.set_mode("scene")
    _cancel_at_first_report(qtbot, dlg)
    assert not (tmp_path / "scene").exists()               # the staged folder is gone too
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".scene")]


# ---------------------------------------------------------------------- train
def test_train_detector_passes_verifier_sequences_and_the_faithful_cascade(qtbot, tmp_path,
                                                                         recorded_detector_training):
    """What the Detector tab hands the trainer (recorded by a stand-in that ends the job at once)."""
    from slicetrack.detection.windows import FAITHFUL_WINDOWS

    calls = recorded_detector_training
    dlg = TrainDialog(base_dir=tmp_path)
    qtbot.addWidget(dlg)
    dlg.set_mode("detector")
    dlg.det_sequences.set_paths([tmp_path / "a"])
    dlg.det_verifier_sequences.set_paths([f"{tmp_path / 'b'}:3", tmp_path / "c"])
    for faithful in (False, True):
        dlg.det_faithful.setChecked(faithful)
        with qtbot.waitSignal(dlg.panel.failed, timeout=10_000):
            assert dlg.run() is not None, dlg.panel.message
        kw = calls[-1]
        assert kw["sequences"] == [str(tmp_path / "a")]
        assert kw["verifier_sequences"] == [f"{tmp_path / 'b'}:3", str(tmp_path / "c")]
        params = kw["params"]
        if faithful:        # the paper's cascade: the same as `train detector --faithful`
            assert not params.verifier and not params.extend_arcs and kw["windows"] == FAITHFUL_WINDOWS
        else:
            assert params.verifier and params.extend_arcs and kw["windows"] is None


def test_train_detector_writes_the_model_and_plots_its_validation(qtbot, data, tmp_path):
    dlg = TrainDialog(base_dir=tmp_path)
    qtbot.addWidget(dlg)
    dlg.set_mode("detector")
    dlg.det_patches.set_paths([data / "patches"])
    dlg.det_sequences.set_paths([data / "seq25"])
    dlg.det_verifier.setChecked(False)
    got = _finish(qtbot, dlg)                       # the strip stage fits three more sets of trees
    out = tmp_path / "model"
    assert got == [str(out)]
    doc = json.loads((out / "detector" / "model.json").read_text())
    assert (out / "detector" / "arrays.npz").exists() and doc["params"]["verifier"] is None
    prov = doc["provenance"]
    v = prov["validation"]
    assert prov["held_out_frames"] > 0 and 0 <= v["recall"] <= 1
    assert {"patches", "examples", "mining 1", "calibrating"} <= set(dlg.panel.stages)
    plots = dlg.panel.plot_area.data
    assert plots["validation"]["series"]["curve"]["y"] == v["curve"]["recall"]
    assert plots["validation"]["series"]["chosen threshold"]["x"] == [v["false_per_frame"]]
    assert plots["pr"]["series"]["curve"]["y"] == v["curve"]["precision"]
    assert plots["stages"]["series"]["windows"]["y"] == list(v["stages"].values())
    # live, while it ran: the hard negatives each mining round found per training frame
    mining = plots["mining"]["series"]["mined per frame"]
    assert mining["x"] == list(range(1, len(mining["x"]) + 1))
    assert 1 <= len(mining["x"]) <= prov["training"]["mining_rounds"]
    assert all(y > 0 for y in mining["y"]) and prov["mined_negatives"] > 0   # a round that mines nothing ends it
    assert f"recall {v['recall']}" in dlg.panel.message
    _shot(dlg, "train_detector")


def test_train_tracker_with_the_shipped_detector(qtbot, data, tmp_path):
    seq = tmp_path / "seq"
    shutil.copytree(data / "seq", seq)                      # training writes det/ into it
    dlg = TrainDialog(base_dir=tmp_path)
    qtbot.addWidget(dlg)
    dlg.set_mode("tracker")
    dlg.trk_sequences.set_paths([seq])
    got = _finish(qtbot, dlg)                       # 37 s beside another test's work on 2 cores
    out = tmp_path / "model"
    assert got == [str(out)]
    assert json.loads((out / "model.json").read_text())["parts"] == {"detector": "detector", "tracker": "tracker"}
    prov = json.loads((out / "tracker" / "model.json").read_text())["provenance"]
    assert prov["thresholds"]["K"] == 10 and 1 <= len(prov["passes"]) <= 2
    assert (out / "detector" / "arrays.npz").exists() and (seq / "det" / "det.txt").exists()
    assert {"proposals", "thresholds"} <= set(dlg.panel.stages)
    assert any(s.startswith("pass 1") for s in dlg.panel.stages)
    mistakes = dlg.panel.plot_area.data["mistakes"]["series"]
    assert mistakes["wrong"]["y"] == [p["wrong"] for p in prov["passes"]]
    assert mistakes["missed"]["y"] == [p["missed"] for p in prov["passes"]]
    live = dlg.panel.plot_area.data["live"]["series"]       # the same figures, plotted after each pass
    assert live["wrong"]["y"] == [p["wrong"] for p in prov["passes"]]
    assert live["right"]["x"] == list(range(1, len(prov["passes"]) + 1))
    _shot(dlg, "train_tracker")


@pytest.mark.parametrize("mode", ["detector", "tracker"])
def test_training_can_be_cancelled(qtbot, data, tmp_path, mode):
    seq = tmp_path / "seq"
    shutil.copytree(data / "seq", seq)
    dlg = TrainDialog(base_dir=tmp_path)
    qtbot.addWidget(dlg)
    dlg.set_mode(mode)
    if mode == "detector":
        dlg.det_patches.set_paths([data / "patches"])
        dlg.det_sequences.set_paths([seq])
    else:
        dlg.trk_sequences.set_paths([seq])
    _cancel_at_first_report(qtbot, dlg)
    assert not (tmp_path / "model" / mode / "model.json").exists()
    assert not (seq / "det").exists()                       # no half-made proposals either


# ---------------------------------------------------------------------- detect
def test_detect_writes_cylinders_that_match_the_truth(qtbot, data, tmp_path):
    from slicetrack.datasets.cylinders_file import read_cylinders_json
    from slicetrack.evaluation.cylinders import evaluate_files

    cloud = data / "scene" / "cloud.ply"
    dlg = DetectDialog(cloud, output=tmp_path / "out")
    qtbot.addWidget(dlg)
    assert dlg.axes() == ("z",) and Path(dlg.model.text()).name == "default"
    got = _finish(qtbot, dlg)
    out = tmp_path / "out"
    assert got == [str(out)]
    rows, _ = read_cylinders_json(out / "cylinders.json")
    run = json.loads((out / "run.json").read_text())
    assert len(rows) == run["cylinders"] >= 1
    assert (out / "seq-z" / "results" / "tracks.txt").exists() and (out / "report.png").exists()
    ev = evaluate_files(out / "cylinders.json", data / "scene" / "scene.json")
    assert len(ev.matches) >= 1                             # real cylinders of the plant, not noise
    assert {"fill", "proposals", "tracking", "recovery"} <= set(dlg.panel.stages)
    assert f"{len(rows)} cylinders" in dlg.panel.message and not dlg.preview.pixmap().isNull()
    _shot(dlg, "detect")


def test_detect_can_be_cancelled(qtbot, data, tmp_path):
    dlg = DetectDialog(data / "scene" / "cloud.ply", output=tmp_path / "out")
    qtbot.addWidget(dlg)
    dlg.axis_boxes["x"].setChecked(True)
    _cancel_at_first_report(qtbot, dlg)
    assert not (tmp_path / "out" / "cylinders.json").exists()


def test_bad_options_are_refused_before_any_work(qtbot, tmp_path):
    dlg = DetectDialog(output=tmp_path / "out")
    qtbot.addWidget(dlg)
    assert dlg.run() is None and "cloud file" in dlg.panel.message and dlg.panel.state == "idle"
    dlg.cloud.setText(str(tmp_path / "missing.ply"))
    assert dlg.run() is None and "missing.ply: no such file" in dlg.panel.message
    train = TrainDialog(base_dir=tmp_path)
    qtbot.addWidget(train)
    assert train.run() is None and "patch folders, sequences or both" in train.panel.message
