"""The Qt-free review of a detection output: statuses, tracks per cylinder, sections, saving, bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from slicetrack.annotator.model import Box
from slicetrack.annotator.review import Review, ReviewError
from slicetrack.annotator.storage import load_document
from slicetrack.cli import main
from slicetrack.datasets.clouds import open_cloud
from slicetrack.datasets.cylinders_file import read_truth_cylinders
from slicetrack.detection.recovery import recover_boxes, recovered_cylinders
from slicetrack.errors import ParameterError
from slicetrack.geometry.cylinders import Cylinder, cylinders_match


def _iou(a, b) -> float:
    ix = max(0.0, min(a.right, b.right) - max(a.left, b.left))
    iy = max(0.0, min(a.bottom, b.bottom) - max(a.top, b.top))
    inter = ix * iy
    return inter / (a.width * a.height + b.width * b.height - inter)


def test_every_cylinder_has_its_tracks_and_a_home(out):
    r = Review(out)
    rows = json.loads((out / "cylinders.json").read_text())["cylinders"]
    assert r.ids() == sorted(c["id"] for c in rows) and len(rows) >= 5
    assert list(r.sequences) == ["z"]
    assert r.counts() == {"pending": len(rows), "accepted": 0, "rejected": 0}
    s = r.sequences["z"]
    for cid in r.ids():
        seq, frame, tid = r.home_of(cid)
        assert seq == "z" and tid is not None
        assert r.cylinder_of("z", tid) == cid
        lo, hi = s.cylinder_frames(r.cylinder(cid))
        # the track's first frame on its cylinder (a track can run on over a pipe the fit left out)
        assert frame == min(f for f in s.document.tracks[tid].frames() if lo <= f <= hi)
    # the tracker's states are there for every box of the tracks
    t = s.document.tracks[r.home_of(r.ids()[0])[2]]
    assert all(s.state_at(f, t.id) in ("Positive", "Online", "Offline", "Negative") for f in t.frames())


def test_the_section_of_a_cylinder_is_the_extent_of_its_points(out):
    """section_box (drawn for missed truth cylinders) holds the box of the cylinder's own points in
    the frame (the scan sees part of each ring, so that box may be smaller) and mostly is it; a
    cylinder far from every plane has none."""
    r = Review(out)
    s = r.sequences["z"]
    cloud = open_cloud(out / "labels.ply").read()
    labels = cloud.fields["cylinder"]
    offsets, indices = s.folder.point_index()
    m = s.mapping
    ious = []
    for cid in r.ids():
        for f in range(1, m.frames + 1):
            idx = indices[offsets[f - 1]:offsets[f]]
            mine = idx[labels[idx] == cid]
            if len(mine) < 100:
                continue
            px = m.world_to_pixel(cloud.xyz[mine].astype(np.float64) + cloud.origin)
            col, row = np.floor(px[:, 0]), np.floor(px[:, 1])
            pts = Box(col.min() + 1, row.min() + 1, col.max() - col.min() + 1, row.max() - row.min() + 1)
            sec = s.section_box(r.cylinder(cid), f)
            assert sec is not None, (cid, f)
            e = 2 + 0.05 * max(sec.width, sec.height)       # noise and the inlier band
            assert (sec.left - e <= pts.left and pts.right <= sec.right + e and sec.top - e <= pts.top
                    and pts.bottom <= sec.bottom + e), (cid, f, sec, pts)
            ious.append(_iou(sec, pts))
    assert len(ious) >= 50 and np.median(ious) > 0.8
    far = Cylinder(99, [0, 0, 50], [0, 0, 51], 0.1)
    assert s.section_box(far, 3) is None


def test_status_changes_are_observed_and_saved_as_cylinders_and_gt(out):
    r = Review(out)
    seen = []
    r.subscribe(lambda what, cid: seen.append((what, cid)))
    ids = r.ids()
    r.select(ids[0])
    r.set_status(ids[0], "accepted")
    r.set_status(ids[1], "rejected")
    r.set_status(ids[2], "accepted")
    r.set_status(ids[2], "accepted")            # no change, no notification
    assert seen == [("selection", ids[0]), ("status", ids[0]), ("status", ids[1]), ("status", ids[2])]
    assert r.dirty
    with pytest.raises(ValueError, match="status 'maybe'"):
        r.set_status(ids[0], "maybe")
    paths = r.save()
    assert not r.dirty
    saved = read_truth_cylinders(paths["cylinders"])
    assert sorted(c["id"] for c in saved) == [ids[0], ids[2]]
    assert Cylinder.from_json(saved[0]) == r.cylinder(ids[0])
    doc = load_document(out / "seq-z")               # the gt: the accepted cylinders' tracks only
    accepted_tracks = {t for c in (ids[0], ids[2]) for t in r.tracks_of(c, "z")}
    assert set(doc.tracks) == accepted_tracks
    for tid, t in doc.tracks.items():
        # no truth loaded: the scene's instance id is unknown; the reviewed cylinder is in the note
        assert t.cylinder_id is None and t.note == f"det:{r.cylinder_of('z', tid)}"
        assert r.cylinder_of("z", tid) in (ids[0], ids[2]) and t.orientation in ("invariant", "variant")
        assert t.frames() == r.sequences["z"].document.tracks[tid].frames()
    # with a truth loaded, cylinder_id is the matched truth cylinder's (the contract's instance id)
    from slicetrack.evaluation.cylinders import evaluate_cylinders

    truth = [Cylinder.from_json(t) for t in read_truth_cylinders(out / "truth.json")]
    ev = evaluate_cylinders(r.cylinders(), truth)
    r.set_truth(truth, ev.matches)
    r.save()
    matched = dict(ev.matches)
    for tid, t in load_document(out / "seq-z").tracks.items():
        assert t.cylinder_id == matched.get(r.cylinder_of("z", tid))
    # reopening restores the statuses
    again = Review(out)
    assert [again.status(i) for i in ids[:3]] == ["accepted", "rejected", "accepted"]
    assert all(again.status(i) == "pending" for i in ids[3:])


def test_edited_tracks_and_replaced_cylinders_survive_a_reopen(out):
    from slicetrack.annotator import commands as cmd

    r = Review(out)
    cid = r.ids()[0]
    tid = r.tracks_of(cid, "z")[0]
    doc = r.sequences["z"].document
    a, b = doc.tracks[tid].span()
    c = cmd.EndTrackHere(tid, (a + b) // 2)
    c.redo(doc)
    shorter = Cylinder(0, r.cylinder(cid).p0, r.cylinder(cid).midpoint, r.cylinder(cid).radius, "invariant", 10, 0.5)
    got = r.replace(cid, [shorter, shorter])
    assert got[0] == cid and got[1] == max(r.ids())
    assert r.entries[cid].corrected and r.status(cid) == "pending" and r.cylinder(cid).id == cid
    assert r.entries[got[1]].parent == cid
    r.save_state()
    again = Review(out)
    assert again.sequences["z"].document.tracks[tid].span() == (a, (a + b) // 2)
    assert again.cylinder(cid) == r.cylinder(cid) and again.entries[cid].corrected
    assert len(again.entries) == len(r.entries)
    assert Review(out, restore=False).sequences["z"].document.tracks[tid].span() == (a, b)


def test_replacing_drops_the_pieces_of_an_earlier_recovery(out):
    r = Review(out)
    cid = r.ids()[0]
    c = r.cylinder(cid)
    half = Cylinder(0, c.p0, c.midpoint, c.radius, c.orientation, 5, c.score)
    other = Cylinder(0, c.midpoint, c.p1, c.radius, c.orientation, 5, c.score)
    r.set_status(cid, "rejected")
    first = r.replace(cid, [half, other])
    assert r.entries[first[1]].parent == cid and r.status(first[1]) == "rejected"   # the status is kept
    n = len(Review(out, restore=False).entries)
    assert len(r.entries) == n + 1
    r.replace(cid, [half, other])
    assert len(r.entries) == n + 1                 # the earlier piece went, the new one came
    assert len([i for i, e in r.entries.items() if e.parent == cid]) == 1
    r.replace(cid, [c])
    assert [i for i, e in r.entries.items() if e.parent == cid] == [] and len(r.entries) == n
    # a piece opens on its parent's track, never on another cylinder's
    got = r.replace(cid, [half, other])
    assert r.tracks_of(got[1], "z") in ([], r.tracks_of(cid, "z"))


def test_a_state_from_an_earlier_detection_is_set_aside(out):
    r = Review(out)
    r.set_status(r.ids()[0], "accepted")
    r.save_state()
    assert Review(out).status(r.ids()[0]) == "accepted" and Review(out).note == ""
    # detect ran again into the folder: other cylinders
    rows = json.loads((out / "cylinders.json").read_text())
    rows["cylinders"] = rows["cylinders"][1:]
    (out / "cylinders.json").write_text(json.dumps(rows))
    again = Review(out)
    assert "earlier detection" in again.note and not (out / "review" / "state.json").exists()
    assert list((out / "review").glob("state.*.stale.json"))
    assert again.counts()["accepted"] == 0 and len(again.entries) == len(rows["cylinders"])


def test_content_keys_survive_copies():
    """Undo restores copies of tracks; a copy has the same key, an edit another."""
    from slicetrack.annotator.model import Track, keyframe_of

    t = Track(1, "invariant")
    t.keyframes[1] = keyframe_of(Box(1, 2, 3, 4))
    t.keyframes[3] = keyframe_of(Box(2, 2, 3, 4))
    c = t.copy()
    assert c.content_key() == t.content_key() and c.keyframes.version != t.keyframes.version
    c.keyframes[3] = keyframe_of(Box(2, 2, 3, 5))
    assert c.content_key() != t.content_key()


def test_truth_statuses(out):
    r = Review(out)
    truth = [Cylinder.from_json(t) for t in read_truth_cylinders(out / "truth.json")]
    assert r.truth_status(r.ids()[0]) is None
    from slicetrack.evaluation.cylinders import evaluate_cylinders

    ev = evaluate_cylinders(r.cylinders(), truth)
    r.set_truth(truth, ev.matches)
    assert {r.truth_status(i) for i in r.ids()} <= {"true", "false"}
    assert sum(r.truth_status(i) == "true" for i in r.ids()) == len(ev.matches)
    assert {t.id for t in r.missed()} == set(ev.missed)


def test_recovering_a_tracks_boxes_gives_back_its_cylinder(out):
    r = Review(out)
    s = r.sequences["z"]
    cloud = open_cloud(out / "labels.ply").read()
    xyz = cloud.xyz.astype(np.float64) + cloud.origin - s.mapping.origin
    offsets, indices = s.folder.point_index()
    for cid in r.ids()[:3]:
        t = s.document.tracks[r.tracks_of(cid, "z")[0]]
        frames = np.array(t.frames())
        boxes = np.array([t.box_at(f)[0].as_tuple() for f in frames])
        got = recovered_cylinders(recover_boxes(frames, boxes, xyz, s.mapping, offsets, indices,
                                                orientation=t.orientation), s.mapping.origin)
        assert got and cylinders_match(got[0], r.cylinder(cid))
    with pytest.raises(ParameterError, match="2 frames and 1 boxes"):
        recover_boxes(np.array([1, 2]), np.ones((1, 4)), xyz, s.mapping, offsets, indices, orientation="invariant")
    with pytest.raises(ParameterError, match="orientation"):
        recover_boxes(np.array([1]), np.ones((1, 4)), xyz, s.mapping, offsets, indices, orientation="round")


def test_bad_folders_are_one_clear_error(out, tmp_path, capsys):
    with pytest.raises(ReviewError, match="no cylinders.json"):
        Review(tmp_path)
    other = tmp_path / "bare"
    other.mkdir()
    shutil.copy(out / "cylinders.json", other)
    with pytest.raises(ReviewError, match="no seq-<axis>/"):
        Review(other)
    (out / "review").mkdir()
    (out / "review" / "state.json").write_text("{not json")
    with pytest.raises(ReviewError, match="unreadable review state"):
        Review(out)
    assert main(["review", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no cylinders.json" in err[0]
    shutil.rmtree(out / "review")
    (tmp_path / "t.json").write_text('{"cylinders": [{"id": 1}]}')
    assert main(["review", str(out), "--truth", str(tmp_path / "t.json")]) == 2
    assert "missing" in capsys.readouterr().err


def test_a_document_with_numpy_boxes_serialises():
    """LK propagation gives float32 boxes; the review state and the autosave must still write them."""
    from slicetrack.annotator.model import Document, Track, keyframe_of
    from slicetrack.annotator.storage import document_from_json, document_to_json

    doc = Document(5, 50, 40)
    t = Track(1, "variant", 3)
    t.keyframes[2] = keyframe_of(Box(*np.array([3, 4, 5, 6], np.float32)))
    t.keyframes[np.int64(4)] = keyframe_of(Box(1.0, 2.0, 3.0, 4.0), visibility=np.float32(0.5))
    doc.tracks[1] = t
    back = document_from_json(json.loads(json.dumps(document_to_json(doc))))
    assert back.tracks[1].box_at(2)[0] == Box(3, 4, 5, 6) and back.tracks[1].keyframes[4].visibility == 0.5
    assert back.tracks[1].cylinder_id == 3 and back.tracks[1].orientation == "variant"

