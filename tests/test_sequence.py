"""Sequence folders, MOT text files and their sidecars."""

from __future__ import annotations

import configparser

import numpy as np
import pytest

from slicetrack.datasets import MotTable, SequenceFolder, read_mot, write_mot
from slicetrack.datasets import sidecars
from slicetrack.datasets.sequence import SEQINFO_KEYS, SeqInfo, read_seqinfo, staged_folder, write_seqinfo
from slicetrack.errors import MotFormatError, SequenceError
from slicetrack.slicing import SliceMapping, slice_cloud
from slicetrack.slicing.output import write_sequence


@pytest.fixture
def seq(tmp_path):
    pts = np.random.default_rng(0).uniform(0, 1, (5000, 3))
    res = slice_cloud(pts, source={"hash": "blake2b:test"})
    return SequenceFolder(write_sequence(res, tmp_path / "SEQ")), res


# ---------------------------------------------------------------------- MOT files written by others
@pytest.mark.parametrize("name", ["TUD-Campus-gt.txt", "TUD-Campus-result.txt"])
def test_shared_mot_files_load_and_round_trip(shared, tmp_path, name):
    src = shared / "data" / "mot" / name
    table = read_mot(src, kind="gt" if "gt" in name else "results")
    assert table.layout == 10 and len(table) == len(src.read_text().split())
    write_mot(tmp_path / name, table)
    back = read_mot(tmp_path / name)
    np.testing.assert_array_equal(back.values, table.values)
    # the text itself is kept where it was already in shortest form
    original = [list(map(float, ln.split(","))) for ln in src.read_text().split()]
    np.testing.assert_array_equal(np.asarray(original), back.values)


def test_tud_campus_facts(shared):
    gt = read_mot(shared / "data" / "mot" / "TUD-Campus-gt.txt")
    assert gt.frame.min() == 1 and gt.frame.max() == 71 and len(set(gt.ids)) == 8


def test_gt_table_round_trip_keeps_every_value(tmp_path):
    rng = np.random.default_rng(1)
    boxes = np.round(rng.uniform(0, 500, (40, 4)), 3)
    table = MotTable.gt(rng.integers(1, 30, 40), rng.integers(1, 9, 40), boxes,
                        flag=rng.integers(0, 2, 40), visibility=rng.uniform(0, 1, 40))
    write_mot(tmp_path / "gt.txt", table)
    back = read_mot(tmp_path / "gt.txt")
    assert back.columns == table.columns
    np.testing.assert_array_equal(back.values, table.values)


@pytest.mark.parametrize("text, kind, problem", [
    ("1,1,1,1,1,1,1,1,1\n1,1,1,1\n", "gt", ":2: 4 columns"),
    ("1,1,1,1,1,1,1,1\n", "gt", ":1: 8 columns"),
    ("0,1,1,1,1,1,1,1,1\n", "gt", ":1: frame 0"),
    ("1.5,1,1,1,1,1,1,1,1\n", "gt", ":1: frame 1.5"),
    ("1,-1,1,1,1,1,1,1,1\n", "gt", ":1: id -1 must be >= 1"),
    ("1,2,1,1,-3,1,1,1,1\n", "gt", ":1: negative box"),
    ("1,2,1,1,3,1,1,1,x\n", "gt", ":1: not a number: 'x'"),
    ("\n\n1,2,1,1,3,1,1,1,nan\n", "gt", ":3: non-finite"),
])
def test_mot_errors_name_the_line(tmp_path, text, kind, problem):
    (tmp_path / "f.txt").write_text(text)
    with pytest.raises(MotFormatError) as info:
        read_mot(tmp_path / "f.txt", kind=kind)
    assert problem in str(info.value) and str(tmp_path / "f.txt") in str(info.value)


def test_detections_have_id_minus_one(tmp_path):
    det = MotTable.detections([1, 2], [[1, 2, 3, 4], [5, 6, 7, 8]], [0.9, 0.25])
    write_mot(tmp_path / "det.txt", det)
    assert (tmp_path / "det.txt").read_text().splitlines()[0] == "1,-1,1,2,3,4,0.9,-1,-1,-1"
    assert len(read_mot(tmp_path / "det.txt", kind="det")) == 2


# ---------------------------------------------------------------------- the sequence folder
def test_written_sequence_follows_the_contract(seq):
    folder, res = seq
    ini = configparser.ConfigParser()
    ini.optionxform = str
    ini.read(folder.path / "seqinfo.ini")
    assert tuple(ini["Sequence"].keys()) == SEQINFO_KEYS
    assert folder.frames == res.frames and folder.check_images() == []
    img = folder.read_image(3)
    assert img.dtype == np.uint8 and img.shape == (res.mapping.height, res.mapping.width)
    np.testing.assert_array_equal(img, res.render(3))
    mapping = SliceMapping.from_json(folder.slices_json())
    assert mapping.frames == res.frames and mapping.counts == tuple(res.counts)
    offsets, indices = folder.point_index()
    np.testing.assert_array_equal(offsets, res.offsets)
    np.testing.assert_array_equal(indices, res.indices)


def test_gt_det_results_round_trip(seq):
    folder, _ = seq
    gt = MotTable.gt([1, 1, 2], [1, 2, 1], [[1, 1, 5, 5], [10, 10, 3, 4], [2, 1, 5, 5]], flag=[1, 0, 1],
                     visibility=[1, 0.5, 0.75])
    tracks = [sidecars.TrackInfo(1, "invariant", 7, "a, \"quoted\" note"), sidecars.TrackInfo(2, "variant")]
    folder.write_gt(gt, tracks, keyframes=np.array([[1, 1], [2, 1]]))
    assert sidecars.read_labels(folder.path / "gt" / "labels.txt") == ["ingredient"]
    np.testing.assert_array_equal(folder.read_gt().values, gt.sorted().values)
    assert folder.read_tracks() == tracks
    np.testing.assert_array_equal(folder.read_keyframes(), [[1, 1], [2, 1]])

    props = sidecars.Proposals(np.array([2, 1]), np.array([[1, 2, 3, 4.5], [5, 6, 7, 8]]),
                               np.array([0.75, 0.5]), ("variant", "invariant"))
    folder.write_det(props)
    det = folder.read_det()
    back = folder.read_proposals()
    np.testing.assert_array_equal(det.frame, back.frame)          # same rows, same order
    np.testing.assert_array_equal(det.boxes, back.boxes)
    assert back.orientation == props.orientation

    results = MotTable.results([1, 2], [1, 1], [[1, 1, 5, 5], [2, 1, 5, 5]], 0.8)
    folder.write_results(results, [sidecars.ResultTrack(1, "invariant", 3, 1, 2)],
                         [(2, 1, "Online"), (1, 1, "Positive")])
    np.testing.assert_array_equal(folder.read_results().values, results.values)
    assert sidecars.read_states(folder.path / "results" / "states.csv") == [(1, 1, "Positive"), (2, 1, "Online")]
    assert sidecars.read_result_tracks(folder.path / "results" / "tracks.csv")[0].cylinder == 3


def test_gt_refuses_unknown_tracks_and_frames(seq):
    folder, _ = seq
    with pytest.raises(SequenceError, match="without a row in tracks.csv"):
        folder.write_gt(MotTable.gt([1], [5], [[1, 1, 2, 2]]), [sidecars.TrackInfo(1, "variant")])
    with pytest.raises(SequenceError, match="outside"):
        folder.write_gt(MotTable.gt([999], [1], [[1, 1, 2, 2]]), [sidecars.TrackInfo(1, "variant")])


@pytest.mark.parametrize("text, problem", [
    ("id,orientation,cylinder_id,note\n1,sideways,,\n", ":2: orientation 'sideways'"),
    ("id,orientation,cylinder_id,note\n1,variant,,\n1,variant,,\n", ":3: track id 1 appears twice"),
    ("id,orient\n", ":1: header"),
    ("", "empty file"),
])
def test_tracks_csv_errors(tmp_path, text, problem):
    (tmp_path / "tracks.csv").write_text(text)
    with pytest.raises(MotFormatError, match=problem):
        sidecars.read_tracks(tmp_path / "tracks.csv")


def test_seqinfo_requires_its_keys(tmp_path):
    write_seqinfo(tmp_path / "seqinfo.ini", SeqInfo("s", 3, 10, 20))
    assert read_seqinfo(tmp_path) == SeqInfo("s", 3, 10, 20)
    (tmp_path / "seqinfo.ini").write_text("[Sequence]\nname=s\nseqLength=3\n")
    with pytest.raises(SequenceError, match="missing keys"):
        read_seqinfo(tmp_path)
    with pytest.raises(SequenceError, match="no such folder"):
        SequenceFolder(tmp_path / "nothing")
    (tmp_path / "plain").mkdir()
    with pytest.raises(SequenceError, match="not a sequence folder"):
        SequenceFolder(tmp_path / "plain")


def test_staged_folder_leaves_nothing_on_failure(tmp_path):
    with pytest.raises(RuntimeError):
        with staged_folder(tmp_path / "out") as stage:
            (stage / "half.txt").write_text("x")
            raise RuntimeError("boom")
    assert not (tmp_path / "out").exists()
    assert list(tmp_path.iterdir()) == []


def test_write_refuses_a_different_sequence(seq, tmp_path):
    folder, res = seq
    other = slice_cloud(np.random.default_rng(9).uniform(0, 1, (500, 3)), source={"hash": "blake2b:other"})
    with pytest.raises(SequenceError, match="different sequence"):
        write_sequence(other, folder.path)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "file.txt").write_text("keep me")
    with pytest.raises(SequenceError, match="not a sequence folder"):
        write_sequence(other, tmp_path / "junk")
    assert (tmp_path / "junk" / "file.txt").read_text() == "keep me"
    write_sequence(res, folder.path)  # the same sequence again: replaced in place
    assert SequenceFolder(folder.path).frames == res.frames


def test_the_point_index_is_written_as_np_savez_writes_it(tmp_path):
    """``points.npz`` is written a megabyte at a time, and its members are ``np.savez``'s, byte for byte."""
    import zipfile

    from slicetrack.datasets.sequence import read_point_index, write_point_index

    for n, dtype in ((0, np.int32), (7, np.int32), (600_001, np.int64)):
        idx = np.arange(n, dtype=dtype)[::-1].copy()
        off = np.array([0, n // 3, n])
        ours = write_point_index(tmp_path / f"p{n}.npz", off, idx)
        np.savez(tmp_path / f"s{n}.npz", offsets=off.astype(np.int64), indices=idx)
        with zipfile.ZipFile(ours) as a, zipfile.ZipFile(tmp_path / f"s{n}.npz") as b:
            assert sorted(a.namelist()) == sorted(b.namelist()) == ["indices.npy", "offsets.npy"]
            for name in a.namelist():
                assert a.read(name) == b.read(name)
        got_off, got_idx = read_point_index(ours)
        np.testing.assert_array_equal(got_off, off)
        np.testing.assert_array_equal(got_idx, idx)
        assert got_idx.dtype == dtype
