"""The annotation window, driven by mouse and key events only (pytest-qt, offscreen).

Open a synthetic sequence without its gt, draw a box, resize it, switch frames, set keyframes and
check the interpolated box, propagate with LK and check it follows the ingredient, set the
orientation, undo and redo, save, reopen, and compare with the synthetic truth.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

pytest.importorskip("PySide6")
from PySide6.QtCore import QPoint, QPointF, QSettings, Qt  # noqa: E402
from PySide6.QtTest import QTest  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from slicetrack.annotator.storage import load_document  # noqa: E402
from slicetrack.cli import main  # noqa: E402
from slicetrack.datasets import SequenceFolder  # noqa: E402


def iou(a, b) -> float:
    ax0, ay0, aw, ah = a
    bx0, by0, bw, bh = b
    ix = max(0.0, min(ax0 + aw, bx0 + bw) - max(ax0, bx0))
    iy = max(0.0, min(ay0 + ah, by0 + bh) - max(ay0, by0))
    inter = ix * iy
    return inter / (aw * ah + bw * bh - inter)


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """A small synthetic plant sliced along z, and a copy of its sequence without gt/."""
    root = tmp_path_factory.mktemp("annot")
    assert main(["synth", "scene", "--preset", "small", "--seed", "4", "-o", str(root / "scene"), "-q"]) == 0
    assert main(["synth", "sequence", str(root / "scene"), "-o", str(root / "truth"), "-q"]) == 0
    truth = SequenceFolder(root / "truth")
    gt, tracks = truth.read_gt(), truth.read_tracks()
    # the invariant track with the longest run of counting boxes
    best, best_len = None, 0
    for t in tracks:
        rows = gt.select((gt.ids == t.id) & (gt.column("flag") == 1))
        w = rows.boxes[:, 2]
        ok = (w >= 8) & (w <= 80)
        if t.orientation == "invariant" and ok.sum() > best_len:
            best, best_len = t.id, int(ok.sum())
    assert best is not None and best_len >= 8
    rows = gt.select(gt.ids == best)
    boxes = {int(f): tuple(b) for f, b in zip(rows.frame, rows.boxes)}
    work = root / "work"
    shutil.copytree(root / "truth", work)
    shutil.rmtree(work / "gt")
    return work, boxes


def _viewport_point(window, x: float, y: float) -> QPoint:
    return window.view.mapFromScene(QPointF(x, y))


def _drag(widget, a: QPoint, b: QPoint) -> None:
    QTest.mousePress(widget, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, a)
    for t in np.linspace(0, 1, 5)[1:]:
        QTest.mouseMove(widget, QPoint(int(a.x() + (b.x() - a.x()) * t), int(a.y() + (b.y() - a.y()) * t)))
    QTest.mouseRelease(widget, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, b)


def _activate(qtbot, window) -> None:
    """Show a window and make it the active one (window shortcuts need an active window)."""
    window.show()
    qtbot.waitExposed(window)
    window.windowHandle().requestActivate()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is window, timeout=5000)
    window.view.setFocus()


def _key(window, key, modifier=Qt.KeyboardModifier.NoModifier, times: int = 1) -> None:
    for _ in range(times):
        QTest.keyClick(window.view, key, modifier)


def test_label_a_synthetic_track_end_to_end(qtbot, labelled, tmp_path):
    from slicetrack.app.window import AnnotationWindow

    work, truth = labelled
    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)
    window = AnnotationWindow(work, settings=settings)
    qtbot.addWidget(window)
    window.resize(1300, 900)
    _activate(qtbot, window)
    frames = sorted(truth)
    f0 = frames[0] + 1 if len(frames) > 10 else frames[0]

    # go to f0 with keys only
    _key(window, Qt.Key.Key_Home)
    _key(window, Qt.Key.Key_D, times=f0 - 1)
    assert window.session.frame == f0

    # zoom in on the ingredient with the wheel-free keys (+) after centring it
    l, t, w, h = truth[f0]
    window.view.centerOn(QPointF(l - 1 + w / 2, t - 1 + h / 2))
    _key(window, Qt.Key.Key_Plus, times=6)
    window.view.centerOn(QPointF(l - 1 + w / 2, t - 1 + h / 2))

    # draw a box a little too small, then drag its bottom-right corner onto the ingredient's
    _key(window, Qt.Key.Key_W)
    assert window.view.draw_mode
    _drag(window.view.viewport(), _viewport_point(window, l - 1, t - 1),
          _viewport_point(window, l - 1 + w - 3, t - 1 + h - 3))
    assert len(window.doc.tracks) == 1
    tid = window.session.selected
    drawn = window.doc.track(tid).box_at(f0)[0]
    assert drawn.left == l and drawn.top == t and drawn.width == w - 3
    _drag(window.view.viewport(), _viewport_point(window, l - 1 + w - 3, t - 1 + h - 3),
          _viewport_point(window, l - 1 + w, t - 1 + h))
    box = window.doc.track(tid).box_at(f0)[0]
    assert iou(box.as_tuple(), truth[f0]) > 0.9

    # a second keyframe 4 frames on, drawn with the track still selected
    f1 = f0 + 4
    assert f1 in truth
    _key(window, Qt.Key.Key_D, times=4)
    l1, t1, w1, h1 = truth[f1]
    window.view.centerOn(QPointF(l1 - 1 + w1 / 2, t1 - 1 + h1 / 2))
    _key(window, Qt.Key.Key_W)
    _drag(window.view.viewport(), _viewport_point(window, l1 - 1, t1 - 1),
          _viewport_point(window, l1 - 1 + w1, t1 - 1 + h1))
    track = window.doc.track(tid)
    assert len(window.doc.tracks) == 1 and set(track.keyframes) == {f0, f1}

    # the frames between are interpolated; K makes one a keyframe and back
    _key(window, Qt.Key.Key_A, times=2)
    mid, is_key, _ = track.box_at(f0 + 2)
    assert not is_key
    a, b = track.box_at(f0)[0], track.box_at(f1)[0]
    np.testing.assert_allclose(mid.as_tuple(), [(x + y) / 2 for x, y in zip(a.as_tuple(), b.as_tuple())])
    _key(window, Qt.Key.Key_K)
    assert window.doc.track(tid).box_at(f0 + 2)[1]
    _key(window, Qt.Key.Key_K)
    assert not window.doc.track(tid).box_at(f0 + 2)[1]

    # propagate forward from f1 with the LK template tracker, then accept
    _key(window, Qt.Key.Key_D, times=2)
    assert window.session.frame == f1
    _key(window, Qt.Key.Key_F)
    qtbot.waitUntil(lambda: bool(window.session.proposals), timeout=20_000)
    proposals = dict(window.session.proposals)
    _key(window, Qt.Key.Key_Return)
    assert not window.session.proposals
    followed = [f for f in proposals if f in truth]
    assert len(followed) >= 3
    good = [f for f in followed if iou(window.doc.track(tid).box_at(f)[0].as_tuple(), truth[f]) >= 0.5]
    assert len(good) >= 0.8 * len(followed), (len(good), len(followed))

    # orientation, undo, redo
    _key(window, Qt.Key.Key_I)
    assert window.doc.track(tid).orientation == "invariant"
    _key(window, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    assert window.doc.track(tid).orientation == ""
    _key(window, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier | Qt.KeyboardModifier.ShiftModifier)
    assert window.doc.track(tid).orientation == "invariant"

    # save, reopen, compare with the truth
    _key(window, Qt.Key.Key_S, Qt.KeyboardModifier.ControlModifier)
    assert (work / "gt" / "gt.txt").exists() and not window.dirty
    saved = load_document(work)
    window.close()
    again = AnnotationWindow(work, settings=settings)
    qtbot.addWidget(again)
    assert set(again.doc.tracks) == {tid}
    t_again = again.doc.track(tid)
    assert t_again.orientation == "invariant"
    assert t_again.frames() == saved.track(tid).frames()
    scores = [iou(t_again.box_at(f)[0].as_tuple(), truth[f]) for f in t_again.frames() if f in truth]
    assert np.mean(scores) > 0.7, scores


def test_help_and_status_bar(qtbot, labelled, tmp_path):
    from slicetrack.app.window import SHORTCUTS, AnnotationWindow

    work, truth = labelled
    window = AnnotationWindow(work, settings=QSettings(str(tmp_path / "s.ini"), QSettings.Format.IniFormat))
    qtbot.addWidget(window)
    _activate(qtbot, window)
    QTest.keyClick(window.view, Qt.Key.Key_F1)
    assert window.help_dialog.isVisible()
    assert len(SHORTCUTS) > 15
    f = sorted(truth)[0]
    window.session.go_to(f)
    assert f"frame {f} /" in window.status_frame.text() and "c = " in window.status_frame.text()
    l, t, w, h = truth[f]
    QTest.mouseMove(window.view.viewport(), _viewport_point(window, l + 0.5, t + 0.5))
    assert "world (" in window.status_cursor.text()
