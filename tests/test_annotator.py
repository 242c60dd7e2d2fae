"""The Qt-free annotation document: commands and undo, interpolation, validation, files, autosave."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from slicetrack.annotator.commands import (AcceptProposals, AddBox, DeleteOnFrame, DeleteTrack, EndTrackHere,
                                           MergeTracks, Relabel, SetBox, SplitTrack, ToggleKeyframe, UndoStack)
from slicetrack.annotator.model import Box, Document
from slicetrack.annotator.storage import (autosave_path, document_to_gt, load_document, read_autosave,
                                          save_document)
from slicetrack.cli import main
from slicetrack.datasets import SequenceFolder


def snapshot(doc: Document):
    return {tid: {f: doc.tracks[tid].box_at(f)[0].as_tuple() for f in doc.tracks[tid].frames()}
            for tid in doc.tracks} | {"labels": {t.id: (t.orientation, t.cylinder_id, t.note)
                                                 for t in doc.tracks.values()}}


@pytest.fixture
def doc():
    return Document(50, 200, 100)


def test_interpolation_between_keyframes(doc):
    stack = UndoStack(doc)
    stack.push(AddBox(10, Box(11, 21, 10, 10)))
    stack.push(AddBox(20, Box(31, 21, 20, 10), track=1))
    t = doc.track(1)
    assert t.span() == (10, 20) and len(t.frames()) == 11
    box, is_key, _ = t.box_at(15)
    assert not is_key and box == Box(21, 21, 15, 10)
    assert t.box_at(9) is None and t.box_at(21) is None
    assert [tid for tid, _, _ in doc.boxes_in(12)] == [1]


def test_every_command_undoes_and_redoes_exactly(doc):
    stack = UndoStack(doc)
    stack.push(AddBox(5, Box(1, 1, 10, 10), orientation="invariant"))
    stack.push(AddBox(15, Box(21, 1, 10, 10), track=1))
    stack.push(AddBox(8, Box(50, 50, 8, 8)))
    stack.push(AddBox(12, Box(60, 50, 8, 8), track=2))
    commands = [
        SetBox(1, 10, Box(100, 5, 12, 12)),
        ToggleKeyframe(1, 7),
        ToggleKeyframe(1, 10),
        DeleteOnFrame(1, 12),
        EndTrackHere(1, 13),
        SplitTrack(1, 9),
        MergeTracks(2, 3),
        Relabel(2, orientation="variant", note="n", cylinder_id=4),
        AcceptProposals(None, {20: Box(5, 5, 5, 5), 21: Box(6, 5, 5, 5)}, orientation="variant"),
        DeleteTrack(1),
    ]
    states = [snapshot(doc)]
    for cmd in commands:
        stack.push(cmd)
        states.append(snapshot(doc))
    for k in range(len(commands), 0, -1):
        assert stack.undo()
        assert snapshot(doc) == states[k - 1], commands[k - 1].text
    for k in range(1, len(commands) + 1):
        assert stack.redo()
        assert snapshot(doc) == states[k], commands[k - 1].text
    assert not stack.redo()


def test_delete_on_frame_and_end_track(doc):
    stack = UndoStack(doc)
    stack.push(AddBox(1, Box(1, 1, 4, 4)))
    stack.push(AddBox(9, Box(9, 1, 4, 4), track=1))
    stack.push(DeleteOnFrame(1, 5))
    t = doc.track(1)
    assert t.box_at(5) is None and t.box_at(4) is not None
    assert t.box_at(6)[0] == Box(6, 1, 4, 4)      # it comes back where the interpolation had it
    stack.push(EndTrackHere(1, 7))
    assert t.span() == (1, 7) and doc.track(1).box_at(8) is None


def test_split_and_merge(doc):
    stack = UndoStack(doc)
    stack.push(AddBox(1, Box(1, 1, 4, 4), orientation="variant"))
    stack.push(AddBox(11, Box(11, 1, 4, 4), track=1))
    stack.push(SplitTrack(1, 6))
    assert doc.track(1).span() == (1, 5) and doc.track(2).span() == (6, 11)
    assert doc.track(2).box_at(6)[0] == Box(6, 1, 4, 4) and doc.track(2).orientation == "variant"
    stack.push(MergeTracks(1, 2))
    assert set(doc.tracks) == {1} and doc.track(1).span() == (1, 11)
    assert doc.track(1).box_at(8)[0] == Box(8, 1, 4, 4)


def test_validation(doc):
    stack = UndoStack(doc)
    stack.push(AddBox(1, Box(-5, 1, 10, 10)))
    stack.push(AddBox(3, Box(10, 10, 0, 5), orientation="variant"))
    stack.push(AddBox(1, Box(1, 1, 5, 5), orientation="invariant"))
    stack.push(AddBox(6, Box(1, 1, 5, 5), track=3))
    stack.push(DeleteOnFrame(3, 3))
    problems = {(i.track, i.problem.split(":")[0].split(" ")[0]) for i in doc.validate()}
    assert (1, "no") in problems          # no orientation
    assert (1, "box") in problems         # outside the image
    assert (2, "empty") in problems
    assert (3, "gap") in problems


def test_save_and_load_round_trip(tmp_path):
    assert main(["demo", "-o", str(tmp_path / "d"), "--slice-only", "-q"]) == 0
    seq = tmp_path / "d" / "seq-z"
    folder = SequenceFolder(seq)
    doc = load_document(folder)
    assert doc.tracks == {}
    stack = UndoStack(doc)
    stack.push(AddBox(2, Box(10.5, 20, 8, 9), orientation="invariant"))
    stack.push(AddBox(9, Box(30, 25, 8, 9), track=1))
    stack.push(DeleteOnFrame(1, 5))
    stack.push(AddBox(4, Box(100, 100, 30, 3), orientation="variant"))
    stack.push(Relabel(2, note="strip, near wall", cylinder_id=4))
    save_document(doc, folder)
    back = load_document(folder)
    assert snapshot(back) == snapshot(doc)
    gt, _, keys = document_to_gt(doc)
    assert len(folder.read_gt()) == len(gt)
    np.testing.assert_array_equal(folder.read_keyframes(), keys[np.lexsort((keys[:, 1], keys[:, 0]))])


def test_foreign_gt_loads_every_row(shared, tmp_path):
    # MOT rows of another tool, with a gap, and no keyframes.csv
    assert main(["demo", "-o", str(tmp_path / "d"), "--slice-only", "-q"]) == 0
    seq = SequenceFolder(tmp_path / "d" / "seq-z")
    (seq.path / "gt").mkdir(exist_ok=True)
    (seq.path / "gt" / "gt.txt").write_text("1,7,10,10,5,5,1,1,1\n2,7,12,10,5,5,1,1,1\n5,7,20,10,5,5,1,1,0.5\n")
    doc = load_document(seq)
    t = doc.track(7)
    assert t.frames() == [1, 2, 5] and t.box_at(5)[2].visibility == 0.5
    assert t.orientation == ""


def test_autosave_survives_a_killed_process(tmp_path):
    assert main(["demo", "-o", str(tmp_path / "d"), "--slice-only", "-q"]) == 0
    seq = tmp_path / "d" / "seq-z"
    code = textwrap.dedent(f"""
        import os, signal
        from slicetrack.annotator.commands import AddBox, UndoStack
        from slicetrack.annotator.model import Box
        from slicetrack.annotator.storage import autosave, load_document
        doc = load_document({str(seq)!r})
        stack = UndoStack(doc)
        for k in range(1, 6):
            stack.push(AddBox(k, Box(k, 2, 5, 5), orientation="invariant"))
            autosave(doc, {str(seq)!r})
        print("saved", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == -signal.SIGKILL and "saved" in p.stdout
    assert not (seq / "gt" / "gt.txt").exists()
    recovered = read_autosave(seq)
    assert recovered is not None and len(recovered.tracks) == 5
    assert recovered.track(5).box_at(5)[0] == Box(5, 2, 5, 5)
    save_document(recovered, seq)
    assert not autosave_path(seq).exists() and len(load_document(seq).tracks) == 5
    leftovers = [p for p in (seq / "gt").iterdir() if p.name.endswith(".tmp")]
    assert leftovers == []
