"""The whole loop in the app with mouse and key events only: open a scan, detect, review, correct,
save, and retrain the detector from the corrections (pytest-qt, offscreen)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("PySide6")
from PySide6.QtCore import QPoint, QSettings, Qt  # noqa: E402
from PySide6.QtTest import QTest  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from slicetrack.annotator.storage import load_document  # noqa: E402
from slicetrack.cli import main  # noqa: E402
from slicetrack.datasets.cylinders_file import read_truth_cylinders  # noqa: E402


def _click(widget, pos: QPoint | None = None) -> None:
    QTest.mouseClick(widget, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                     pos if pos is not None else widget.rect().center())


def _type_into(edit, text: str) -> None:
    """Select what the line edit holds and type ``text`` over it."""
    _click(edit)
    QTest.keyClick(edit, Qt.Key.Key_A, Qt.KeyboardModifier.ControlModifier)
    QTest.keyClicks(edit, text)


def test_scan_detect_review_correct_save_retrain(qtbot, tmp_path):
    from slicetrack.app.window import AnnotationWindow

    assert main(["demo", "--slice-only", "-q", "-o", str(tmp_path / "scan")]) == 0
    cloud = tmp_path / "scan" / "cloud.ply"
    out = tmp_path / "detected"
    w = AnnotationWindow(settings=QSettings(str(tmp_path / "s.ini"), QSettings.Format.IniFormat))
    qtbot.addWidget(w)
    w.resize(1400, 900)
    w.show()
    qtbot.waitExposed(w)
    w.windowHandle().requestActivate()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is w, timeout=5000)

    # 1. Ctrl+D: the detect dialog; type the cloud and the output folder, press Run
    QTest.keyClick(w, Qt.Key.Key_D, Qt.KeyboardModifier.ControlModifier)
    dlg = w._run_dialogs[-1]
    qtbot.waitExposed(dlg)
    _type_into(dlg.cloud.edit, str(cloud))
    _type_into(dlg.output.edit, str(out))
    _click(dlg.run_button)
    qtbot.waitUntil(lambda: w.review is not None, timeout=180_000)
    assert dlg.panel.state == "finished" and (out / "cylinders.json").is_file()
    mode = w.review
    r = mode.review
    n = len(r.entries)
    assert n >= 3 and "review" in w.windowTitle()
    dlg.close()
    w.activateWindow()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is w, timeout=5000)

    # 2. review: click the first row and accept every cylinder with Y (each Y moves to the next one)
    table = mode.table.view
    _click(table.viewport(), table.visualRect(mode.table.proxy.index(0, 0)).center())
    assert r.selected == mode.table.ordered_ids()[0]
    w.view.setFocus()
    for _ in range(n):
        QTest.keyClick(w.view, Qt.Key.Key_Y)
    assert r.counts()["accepted"] == n

    # 3. correct: the longest vertical pipe's track ends half way (E); its cylinder is recovered again
    cid = max((c for c in r.ids() if r.cylinder(c).orientation == "invariant" and abs(r.cylinder(c).axis[2]) > 0.99
               and len(r.tracks_of(c, "z")) == 1), key=lambda c: r.cylinder(c).length)   # one track, not a fused run
    before = r.cylinder(cid).length
    _click(table.viewport(), table.visualRect(mode.table.proxy.index(mode.table.row_of(cid), 0)).center())
    tid = w.session.selected
    a, b = w.doc.tracks[tid].span()
    w.view.setFocus()
    half = a + (b - a) // 2
    step = Qt.Key.Key_D if half > w.session.frame else Qt.Key.Key_A
    for _ in range(abs(half - w.session.frame)):
        QTest.keyClick(w.view, step)
    assert w.session.frame == half
    QTest.keyClick(w.view, Qt.Key.Key_E)
    qtbot.waitUntil(lambda: r.entries[cid].corrected, timeout=60_000)
    assert r.cylinder(cid).length < 0.7 * before

    # 4. Ctrl+S: the reviewed cylinders and the sequence's gt
    QTest.keyClick(w.view, Qt.Key.Key_S, Qt.KeyboardModifier.ControlModifier)
    saved = read_truth_cylinders(out / "review" / "cylinders.json")
    assert len(saved) == n
    gt = load_document(out / "seq-z")
    assert tid in gt.tracks and gt.tracks[tid].span() == (a, half)

    # 5. Ctrl+Shift+R: the train dialog on the reviewed sequence; untick the slow verifier, Run
    QTest.keyClick(w.view, Qt.Key.Key_R, Qt.KeyboardModifier.ControlModifier | Qt.KeyboardModifier.ShiftModifier)
    train = w._run_dialogs[-1]
    qtbot.waitExposed(train)
    assert train.det_sequences.paths() == [str(out / "seq-z")]
    _click(train.det_verifier, QPoint(8, train.det_verifier.height() // 2))     # on its box (a form row is wide)
    assert not train.det_verifier.isChecked()
    _click(train.run_button)
    qtbot.waitUntil(lambda: train.panel.state in ("finished", "failed"), timeout=180_000)
    assert train.panel.state == "finished", train.panel.message
    model = out / "model-reviewed" / "detector"
    doc = json.loads((model / "model.json").read_text())
    assert str(out / "seq-z") in json.dumps(doc["provenance"])
    # the retrained detector proposes on the reviewed sequence
    assert main(["proposals", str(out / "seq-z"), "--model", str(out / "model-reviewed"), "-q"]) == 0
    assert (out / "seq-z" / "det" / "det.txt").stat().st_size > 0
    train.close()
    w.close()
