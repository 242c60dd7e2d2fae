"""The window's other ways in and out: slicing a cloud on a worker thread (and cancelling it),
MOT export read back by py-motmetrics, CVAT zip, import of gt, and imported proposals."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

pytest.importorskip("PySide6")
from PySide6.QtCore import QSettings, Qt  # noqa: E402
from PySide6.QtTest import QTest  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from slicetrack.cli import main  # noqa: E402
from slicetrack.datasets import SequenceFolder, read_mot  # noqa: E402
from slicetrack.slicing.params import SliceParams  # noqa: E402


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    root = tmp_path_factory.mktemp("inter")
    assert main(["synth", "scene", "--preset", "small", "--seed", "8", "-o", str(root / "scene"), "-q"]) == 0
    assert main(["synth", "sequence", str(root / "scene"), "-o", str(root / "seq"), "-q"]) == 0
    return root


def _window(qtbot, path, tmp_path):
    from slicetrack.app.window import AnnotationWindow

    w = AnnotationWindow(path, settings=QSettings(str(tmp_path / "s.ini"), QSettings.Format.IniFormat))
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    w.windowHandle().requestActivate()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is w, timeout=5000)
    w.view.setFocus()
    return w


def test_open_cloud_slices_on_a_worker_thread(qtbot, synthetic, tmp_path):
    w = _window(qtbot, None, tmp_path)
    out = tmp_path / "sliced"
    job = w.open_cloud(synthetic / "scene" / "cloud.ply", out, SliceParams(pixel=0.02))
    # the window gets the result through a queued signal, which may arrive before the worker
    # thread has returned from run() and set done: wait for both
    qtbot.waitUntil(lambda: w.folder is not None and job.done.is_set(), timeout=60_000)
    assert w.folder.path == out and w.doc.frames == SequenceFolder(out).frames


def test_slicing_can_be_cancelled(qtbot, synthetic, tmp_path):
    from slicetrack.app.slice_dialog import slicing_job
    from slicetrack.app.workers import run_job

    job = slicing_job(synthetic / "scene" / "cloud.ply", tmp_path / "never", SliceParams())
    failed = []
    job.signals.failed.connect(failed.append)
    job.cancel()
    run_job(job)
    qtbot.waitUntil(lambda: bool(failed), timeout=30_000)
    assert "cancelled" in failed[0]
    assert not (tmp_path / "never").exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_export_is_read_by_motmetrics_and_cvat_zip(qtbot, synthetic, tmp_path):
    motmetrics = pytest.importorskip("motmetrics")
    w = _window(qtbot, synthetic / "seq", tmp_path)
    assert len(w.doc.tracks) > 5
    seq = w.export_mot(tmp_path / "export")
    df = motmetrics.io.loadtxt(str(seq / "gt" / "gt.txt"), fmt="mot16")
    ours = read_mot(synthetic / "seq" / "gt" / "gt.txt")
    assert len(df) == len(ours)
    ours = ours.sorted()
    # py-motmetrics turns MOT's 1-based left/top into 0-based X/Y on reading
    np.testing.assert_allclose(df[["X", "Y", "Width", "Height"]].to_numpy(), ours.boxes - [1, 1, 0, 0])
    np.testing.assert_array_equal(df.index.get_level_values("FrameId").to_numpy(), ours.frame)
    assert (seq / "seqinfo.ini").exists() and (seq / "gt" / "tracks.csv").exists()
    path = w.export_cvat(tmp_path / "cvat.zip")
    with zipfile.ZipFile(path) as z:
        assert {"gt/gt.txt", "gt/labels.txt"} <= set(z.namelist())
        assert z.read("gt/labels.txt").decode().strip() == "ingredient"
        assert z.read("gt/gt.txt").decode().splitlines()[0].count(",") == 8


def test_import_gt_is_undoable(qtbot, synthetic, tmp_path):
    w = _window(qtbot, synthetic / "seq", tmp_path)
    n = len(w.doc.tracks)
    (tmp_path / "other.txt").write_text("3,1,10,10,5,5,1,1,1\n4,1,11,10,5,5,1,1,1\n")
    w.import_gt(tmp_path / "other.txt")
    assert set(w.doc.tracks) == {1} and w.doc.track(1).frames() == [3, 4]
    QTest.keyClick(w.view, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    assert len(w.doc.tracks) == n


def test_imported_proposals_are_accepted_or_rejected_with_mouse_and_keys(qtbot, synthetic, tmp_path):
    src = SequenceFolder(synthetic / "seq")
    gt = src.read_gt()
    f = int(gt.frame[np.argmax(gt.boxes[:, 2] * (gt.column("flag") == 1))])
    rows = gt.in_frame(f)
    # write a det.txt of that frame's truth boxes, and open a copy of the sequence without gt
    import shutil

    work = tmp_path / "work"
    shutil.copytree(synthetic / "seq", work)
    shutil.rmtree(work / "gt")
    (work / "det").mkdir(exist_ok=True)
    (work / "det" / "det.txt").write_text("".join(
        f"{f},-1,{b[0]:g},{b[1]:g},{b[2]:g},{b[3]:g},0.9,-1,-1,-1\n" for b in rows.boxes))
    w = _window(qtbot, work, tmp_path)
    w.import_proposals(work / "det" / "det.txt")
    w.session.go_to(f)
    assert len(w.doc.tracks) == 0
    items = [i for i in w.view.box_items() if i.imported]
    assert len(items) == len(rows)
    # click the first imported box, Enter: it becomes a track
    centre = items[0].rect().center()
    QTest.mouseClick(w.view.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                     w.view.mapFromScene(centre))
    assert w.session.imported_selected == items[0].track
    QTest.keyClick(w.view, Qt.Key.Key_Return)
    assert len(w.doc.tracks) == 1
    if len(rows) > 1:
        items = [i for i in w.view.box_items() if i.imported]
        QTest.mouseClick(w.view.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                         w.view.mapFromScene(items[0].rect().center()))
        QTest.keyClick(w.view, Qt.Key.Key_Escape)       # rejected: gone, no track made
        assert len(w.doc.tracks) == 1 and len([i for i in w.view.box_items() if i.imported]) == len(rows) - 2


def test_annotate_refuses_bad_paths_with_one_line(tmp_path):
    import subprocess
    import sys

    (tmp_path / "notes.doc").write_text("hello")
    (tmp_path / "plain").mkdir()
    for target, problem in ((tmp_path / "missing", "no such file"), (tmp_path / "plain", "not a sequence folder"),
                            (tmp_path / "notes.doc", "unknown point-cloud format")):
        p = subprocess.run([sys.executable, "-m", "slicetrack.cli", "annotate", str(target)], capture_output=True,
                           text=True, timeout=60, env={**__import__("os").environ, "QT_QPA_PLATFORM": "offscreen"})
        assert p.returncode == 2 and problem in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
