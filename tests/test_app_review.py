"""Review mode, driven by mouse and key events (pytest-qt, offscreen): open the demo's detection
output, select in the table and on slices, accept and reject with keys, correct a track and see its
cylinder recovered again, add a missed pipe from a proposal, compare with truth, save and reopen."""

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
from slicetrack.datasets.cylinders_file import read_truth_cylinders  # noqa: E402
from slicetrack.geometry.cylinders import Cylinder, cylinders_match  # noqa: E402


def _window(qtbot, tmp_path, out, **kw):
    from slicetrack.app.review import open_review
    from slicetrack.app.window import AnnotationWindow

    w = AnnotationWindow(settings=QSettings(str(tmp_path / "s.ini"), QSettings.Format.IniFormat))
    qtbot.addWidget(w)
    mode = open_review(w, out, **kw)
    w.resize(1500, 950)
    w.show()
    qtbot.waitExposed(w)
    w.windowHandle().requestActivate()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is w, timeout=5000)
    w.view.setFocus()
    return w, mode


def _key(w, key, modifier=Qt.KeyboardModifier.NoModifier, times: int = 1) -> None:
    for _ in range(times):
        QTest.keyClick(w.view, key, modifier)


def _click_row(mode, cid: int) -> None:
    table = mode.table.view
    row = mode.table.row_of(cid)
    rect = table.visualRect(mode.table.proxy.index(row, 0))
    QTest.mouseClick(table.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, rect.center())


def _click_box(w, box) -> None:
    """Click just inside the left edge of a box (its middle may hold another, smaller box)."""
    p = w.view.mapFromScene(QPointF(box.left - 1 + 1.5, box.top - 1 + box.height / 2))
    QTest.mouseClick(w.view.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, p)


def _drag(widget, a: QPoint, b: QPoint) -> None:
    QTest.mousePress(widget, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, a)
    for t in np.linspace(0, 1, 5)[1:]:
        QTest.mouseMove(widget, QPoint(int(a.x() + (b.x() - a.x()) * t), int(a.y() + (b.y() - a.y()) * t)))
    QTest.mouseRelease(widget, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, b)


def test_select_in_the_table_or_on_a_slice_and_decide_with_keys(qtbot, tmp_path, out):
    w, mode = _window(qtbot, tmp_path, out)
    r = mode.review
    assert "review" in w.windowTitle() and len(mode.table.ordered_ids()) == len(r.entries)
    # the cylinder whose track starts latest: the slice view jumps to its first frame
    late = max(r.ids(), key=lambda c: r.home_of(c)[1])
    seq, frame, tid = r.home_of(late)
    assert frame > 1
    _click_row(mode, late)
    assert r.selected == late and w.session.frame == frame and w.session.selected == tid
    assert mode.last_select_ms < 100
    # its box is drawn in its MDP state's colour, labelled with its cylinder
    items = {i.track: i for i in w.view.box_items() if not i.proposal}
    assert items[tid].label.text().endswith(f" c{late}")
    state = r.sequences["z"].state_at(frame, tid)
    assert items[tid].pen().color() == mode_state_colour(state)

    # N rejects and moves to the next pending cylinder, Y accepts
    _key(w, Qt.Key.Key_N)
    assert r.status(late) == "rejected" and r.selected != late and r.status(r.selected) == "pending"
    other = r.selected
    _key(w, Qt.Key.Key_Y)
    assert r.status(other) == "accepted"
    assert r.counts()["accepted"] == 1 and r.counts()["rejected"] == 1 and "1 accepted" in w.windowTitle()

    # clicking a box on the slice selects its cylinder in the table
    w.session.go_to(3)
    target = next(t for t, _, _ in w.doc.boxes_in(3) if r.cylinder_of("z", t) not in (None, r.selected))
    cid = r.cylinder_of("z", target)
    _click_box(w, w.doc.tracks[target].box_at(3)[0])
    assert r.selected == cid and w.session.selected == target
    assert mode.table.cylinder_at(mode.table.view.currentIndex().row()) == cid
    # ] and [ walk the table
    order = mode.table.ordered_ids()
    _key(w, Qt.Key.Key_BracketRight)
    assert r.selected == order[(order.index(cid) + 1) % len(order)]
    _key(w, Qt.Key.Key_BracketLeft)
    assert r.selected == cid
    # sorting the table by radius changes the walking order, not the selection
    mode.table.view.sortByColumn(2, Qt.SortOrder.DescendingOrder)
    radii = [r.cylinder(c).radius for c in mode.table.ordered_ids()]
    assert radii == sorted(radii, reverse=True)
    assert r.selected == cid
    w.close()


def mode_state_colour(state):
    from slicetrack.app.review import STATE_COLOURS

    return STATE_COLOURS[state]


def test_correct_a_track_and_its_cylinder_is_recovered_again(qtbot, tmp_path, out):
    w, mode = _window(qtbot, tmp_path, out)
    r = mode.review
    # the longest vertical pipe: end its track half way (E) and its cylinder gets half as long
    cid = max((c for c in r.ids() if r.cylinder(c).orientation == "invariant" and abs(r.cylinder(c).axis[2]) > 0.99
               and len(r.tracks_of(c, "z")) == 1), key=lambda c: r.cylinder(c).length)   # one track, not a fused run
    before = r.cylinder(cid)
    _click_row(mode, cid)
    tid = w.session.selected
    a, b = w.doc.tracks[tid].span()
    w.view.setFocus()
    _key(w, Qt.Key.Key_D, times=(b - a) // 2)
    _key(w, Qt.Key.Key_E)
    assert w.doc.tracks[tid].span() == (a, a + (b - a) // 2)
    qtbot.waitUntil(lambda: r.entries[cid].corrected, timeout=30_000)
    after = r.cylinder(cid)
    assert r.status(cid) == "pending"          # a correction does not decide; Y does
    _key(w, Qt.Key.Key_Y)
    assert r.status(cid) == "accepted"
    assert 0.35 < after.length / before.length < 0.65
    assert np.degrees(np.arccos(min(1.0, abs(after.axis @ before.axis)))) < 2
    assert abs(after.radius - before.radius) < 0.1 * before.radius
    # undo (Ctrl+Z): the whole track is back and so is the whole cylinder
    _key(w, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    assert w.doc.tracks[tid].span() == (a, b)
    qtbot.waitUntil(lambda: r.cylinder(cid).length > 0.9 * before.length, timeout=30_000)
    assert cylinders_match(r.cylinder(cid), before)

    # drag one box of the track far off its ring: recovery runs again on the boxes as they are
    w.session.go_to(a + 2)
    box = w.doc.tracks[tid].box_at(a + 2)[0]
    w.view.centerOn(QPointF(box.left + box.width / 2, box.top + box.height / 2))
    start = w.view.mapFromScene(QPointF(box.left - 1 + box.width / 2, box.top - 1 + box.height / 2))
    version = w.doc.tracks[tid].keyframes.version
    _drag(w.view.viewport(), start, start + QPoint(0, 60))
    assert w.doc.tracks[tid].box_at(a + 2)[0].top > box.top
    assert w.doc.tracks[tid].keyframes.version != version
    qtbot.waitUntil(lambda: mode._keys[("z", tid)] == w.doc.tracks[tid].content_key(), timeout=10_000)
    qtbot.waitUntil(lambda: not any(not j.done.is_set() for j in mode._recover_jobs), timeout=30_000)
    assert cylinders_match(r.cylinder(cid), before)      # one bad box of many does not move the fit

    # save (Ctrl+S): the reviewed cylinders and gt/; reopening restores everything
    _key(w, Qt.Key.Key_S, Qt.KeyboardModifier.ControlModifier)
    saved = read_truth_cylinders(out / "review" / "cylinders.json")
    assert [c["id"] for c in saved] == [cid]
    assert Cylinder.from_json(saved[0]) == r.cylinder(cid)
    gt = load_document(out / "seq-z")
    assert list(gt.tracks) == [tid] and gt.tracks[tid].box_at(a + 2)[0] == w.doc.tracks[tid].box_at(a + 2)[0]
    assert not w.windowTitle().endswith("*")
    w.close()
    w2, mode2 = _window(qtbot, tmp_path, out)
    assert mode2.review.status(cid) == "accepted" and mode2.review.entries[cid].corrected
    assert mode2.review.sequences["z"].document.tracks[tid].box_at(a + 2)[0] == gt.tracks[tid].box_at(a + 2)[0]
    w2.close()


def test_a_missed_pipe_is_added_from_a_proposal(qtbot, tmp_path, out):
    """Delete a track (a pipe the tracker missed), show the proposals, click one of its ingredients,
    Enter: a new track of one box; I labels it invariant, F propagates it with LK, Enter accepts, and
    recovery makes it a new accepted cylinder."""
    w, mode = _window(qtbot, tmp_path, out)
    r = mode.review
    cid = max(r.ids(), key=lambda c: r.cylinder(c).radius)
    _click_row(mode, cid)
    tid = w.session.selected
    frame = w.session.frame + 2
    w.session.go_to(frame)
    _key(w, Qt.Key.Key_Delete, Qt.KeyboardModifier.ShiftModifier)
    assert tid not in w.doc.tracks
    mode.proposals_box.setChecked(True)
    imported = w.session.imported
    assert imported is not None and len(imported) > 0
    old = r.cylinder(cid)
    # the proposal on the deleted pipe's ring at this frame
    sec = r.sequences["z"].section_box(old, frame)
    group, box, _ = max(imported.in_frame(frame), key=lambda g: _overlap(g[1], sec))
    _click_box(w, box)
    assert w.session.imported_selected == group
    n = len(r.entries)
    _key(w, Qt.Key.Key_Return)
    new_track = w.session.selected
    assert new_track is not None and new_track != tid
    _key(w, Qt.Key.Key_I)
    _key(w, Qt.Key.Key_F)
    qtbot.waitUntil(lambda: len(w.session.proposals) > 3, timeout=30_000)
    _key(w, Qt.Key.Key_Return)
    assert w.doc.tracks[new_track].count() > 3
    qtbot.waitUntil(lambda: len(r.entries) == n + 1, timeout=30_000)
    new = max(r.ids())
    assert r.status(new) == "accepted" and r.cylinder_of("z", new_track) == new
    c = r.cylinder(new)
    assert abs(c.radius - old.radius) < 0.15 * old.radius
    w.close()


def _overlap(a, b) -> float:
    ix = max(0.0, min(a.right, b.right) - max(a.left, b.left))
    iy = max(0.0, min(a.bottom, b.bottom) - max(a.top, b.top))
    return ix * iy / (a.width * a.height + b.width * b.height - ix * iy)


def test_against_truth_true_false_and_missed(qtbot, tmp_path, out):
    w, mode = _window(qtbot, tmp_path, out, truth=out / "truth.json")
    r = mode.review
    ev = mode.evaluation
    assert mode.colour_mode == "truth"
    assert {row["truth"] for row in r.rows()} <= {"true", "false"}
    assert sum(row["truth"] == "true" for row in r.rows()) == len(ev.matches)
    text = mode.panel.toPlainText()
    assert "against truth.json" in text and f"recall {ev.strict.total.recall:.3f}" in text
    # a missed truth cylinder is drawn on the frames it crosses
    assert r.missed(), "the demo's truth has small pipes its z slices miss"
    miss = r.missed()[0]
    lo, hi = r.sequences["z"].cylinder_frames(miss)
    shown = []
    for f in range(lo, hi + 1):
        w.session.go_to(f)
        shown += [i for i in w.view.box_items() if i.label.text() == f"missed truth {miss.id}"]
    assert shown
    # rejecting a true cylinder makes it missed and lowers the recall in the panel
    true_id = next(row["id"] for row in r.rows() if row["truth"] == "true")
    before = ev.all.total.n_recognised
    mode.select(true_id)
    _key(w, Qt.Key.Key_N)
    assert mode.evaluation.all.total.n_recognised == before - 1
    assert f"{before - 1} of" in mode.panel.toPlainText()
    w.close()


@pytest.fixture(scope="module")
def multi(demo_output, tmp_path_factory):
    """The demo cloud detected along z and x: cylinders fused from the tracks of both axes."""
    d = tmp_path_factory.mktemp("multi") / "out"
    assert main(["detect", str(demo_output / "cloud.ply"), "-o", str(d), "--axes", "z+x", "-q"]) == 0
    return d


def _idle(qtbot, mode, timeout=30_000):
    """Until no recovery is due or running."""
    qtbot.waitUntil(lambda: not mode._recover_timer.isActive() and not mode.changed_tracks()
                    and all(j.done.is_set() for j in mode._recover_jobs), timeout=timeout)
    qtbot.wait(50)


def test_fused_cylinders_undo_redo_and_switching_axes(qtbot, tmp_path, multi):
    from slicetrack.annotator import commands as cmd

    out = shutil.copytree(multi, tmp_path / "out")
    w, mode = _window(qtbot, tmp_path, out)
    r = mode.review
    assert list(r.sequences) == ["z", "x"]
    # a cylinder fused from tracks of both axes (its x pieces' group, which a refit uses, holds a z
    # track too: a z track cut at a flange into two cylinders belongs to the first): nudging one box
    # of its x piece refits it from both
    cid = next(c for c in r.ids() if r.tracks_of(c, "z") and any(
        n == "z" for t in r.tracks_of(c, "x") for n, _ in mode.track_group("x", t)))
    before = r.cylinder(cid)
    mode.select(cid)
    mode.seq_box.setCurrentIndex(1)
    assert mode.seq_name == "x" and r.selected == cid
    pieces = r.tracks_of(cid, "x")
    short = min(pieces, key=lambda t: w.doc.tracks[t].count())
    f = w.doc.tracks[short].span()[0]
    w.push(cmd.SetBox(short, f, w.doc.tracks[short].box_at(f)[0].moved(1, 0)))
    qtbot.waitUntil(lambda: r.entries[cid].corrected, timeout=30_000)
    _idle(qtbot, mode)
    assert abs(r.cylinder(cid).length - before.length) < 0.1 * before.length
    assert r.status(cid) == "pending" and r.cylinder_of("x", short) == cid and r.tracks_of(cid, "z")

    # undo and redo each refit the cylinder (undo restores copies of the tracks)
    cid2 = next(c for c in r.ids() if r.tracks_of(c, "z") and not r.tracks_of(c, "x"))
    mode.select(cid2)
    assert mode.seq_name == "z"
    tracks = r.tracks_of(cid2, "z")
    tid = max(tracks, key=lambda t: w.doc.tracks[t].count())
    # the cylinder of its longest track alone (another piece beside it would hold its far end)
    for other in tracks:
        if other != tid:
            w.push(cmd.DeleteTrack(other))
    _idle(qtbot, mode)
    assert r.tracks_of(cid2, "z") == [tid]
    a, b = w.doc.tracks[tid].span()
    full = r.cylinder(cid2).length
    w.push(cmd.EndTrackHere(tid, (a + b) // 2))
    qtbot.waitUntil(lambda: r.cylinder(cid2).length < 0.7 * full, timeout=30_000)
    w.undo_stack.undo()
    qtbot.waitUntil(lambda: r.cylinder(cid2).length > 0.9 * full, timeout=30_000)
    w.undo_stack.redo()
    qtbot.waitUntil(lambda: r.cylinder(cid2).length < 0.7 * full, timeout=30_000)

    # an edit, then straight to the other axis: the fit still happens (the first box gone, the
    # cylinder starts higher: by a slice for a vertical pipe, by less for a tilted one, whose ends
    # are its inliers' extent along its axis; without the refit it would not move at all)
    _idle(qtbot, mode)
    low = min(r.cylinder(cid2).p0[2], r.cylinder(cid2).p1[2])
    w.push(cmd.DeleteOnFrame(tid, a))
    mode.seq_box.setCurrentIndex(1)
    assert mode.seq_name == "x"
    _idle(qtbot, mode)
    assert min(r.cylinder(cid2).p0[2], r.cylinder(cid2).p1[2]) > low + 0.02

    # switching back and forth neither piles up observers nor changes the selection
    mode.seq_box.setCurrentIndex(0)
    n_obs = len(r.sequences["z"].document._observers)
    mode.select(cid)
    for i in (1, 0, 1, 0, 1, 0):
        mode.seq_box.setCurrentIndex(i)
    assert len(r.sequences["z"].document._observers) == n_obs and r.selected == cid
    w.close()


def test_two_fits_of_a_new_track_make_one_cylinder(qtbot, tmp_path, out):
    """A second fit started before the first ends (R during the automatic one) adds no duplicate."""
    w, mode = _window(qtbot, tmp_path, out)
    r = mode.review
    cid = r.ids()[0]
    tid = r.tracks_of(cid, "z")[0]
    r.link_track("z", tid, None)              # a track with no cylinder (as a person drew it)
    del r.entries[cid]
    n = len(r.entries)
    mode.recover(tid)
    mode.recover(tid)
    _idle(qtbot, mode)
    assert len(r.entries) == n + 1 and r.status(r.cylinder_of("z", tid)) == "accepted"
    w.close()
