"""MOT metrics of tracker results: py-motmetrics' published TUD-Campus figures, TrackEval's HOTA,
ignore regions (flag 0), hand-computed HOTA, sequence folders and their errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from slicetrack.datasets.mot import MotTable, read_mot, write_mot
from slicetrack.datasets.sequence import SeqInfo, SequenceFolder, write_seqinfo
from slicetrack.datasets.sidecars import TrackInfo
from slicetrack.errors import MotFormatError, ParameterError, SequenceError, SlicetrackError
from slicetrack.evaluation.tracks import (HOTA_ALPHAS, evaluate_sequence_tracks, evaluate_tracks, format_metrics,
                                          hota_scores)
from slicetrack.geometry.boxes import iou_matrix

MOT = Path(__file__).parents[2] / "shared" / "data" / "mot"

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")


@pytest.fixture(scope="module")
def tud():
    if not (MOT / "TUD-Campus-gt.txt").exists():
        pytest.skip(f"{MOT}: the shared MOT sample files (TUD-Campus) are not there")
    return (read_mot(MOT / "TUD-Campus-gt.txt", kind="gt"),
            read_mot(MOT / "TUD-Campus-result.txt", kind="results"))


def results(rows) -> MotTable:
    r = np.asarray(rows, float).reshape(-1, 6)
    return MotTable.results(r[:, 0], r[:, 1], r[:, 2:6])


def truth(rows) -> MotTable:
    """rows of ``frame, id, left, top, width, height[, flag]``."""
    r = np.asarray([list(x) + [1] * (7 - len(x)) for x in rows], float).reshape(-1, 7)
    return MotTable.gt(r[:, 0], r[:, 1], r[:, 2:6], flag=r[:, 6])


# ------------------------------------------------------------------------------- reference figures
def test_tud_campus_reproduces_py_motmetrics_published_figures(tud):
    m = evaluate_tracks(*tud, iou=0.5)
    # py-motmetrics' README / tests/test_metrics.py::test_motchallenge_files, TUD-Campus row
    expected = dict(idf1=0.557659, idp=0.729730, idr=0.451253, recall=0.582173, precision=0.941441,
                    mota=0.526462)
    for k, v in expected.items():
        assert getattr(m, k) == pytest.approx(v, abs=1e-6), k
    assert (m.n_gt_tracks, m.mt, m.pt, m.ml, m.fp, m.fn, m.id_switches, m.fragmentations) == \
        (8, 1, 6, 1, 13, 150, 7, 7)
    # motmetrics' MOTP is the mean 1 - IoU of the matches (0.277201); ours is the mean IoU
    assert m.motp == pytest.approx(1 - 0.277201, abs=1e-6)
    assert (m.n_frames, m.n_gt_boxes, m.n_result_tracks, m.n_result_boxes, m.n_ignored) == (71, 359, 13, 222, 0)


def test_tud_campus_hota_equals_trackeval(tud):
    m = evaluate_tracks(*tud)
    # trackeval.metrics.HOTA().eval_sequence (TrackEval 1.3.0) on the same per-frame IoU matrices
    assert m.hota == pytest.approx(0.3913974378451139, abs=1e-12)
    assert m.deta == pytest.approx(0.418047030142763, abs=1e-12)
    assert m.assa == pytest.approx(0.36912068120832836, abs=1e-12)
    assert m.loca == pytest.approx(0.770052227022172, abs=1e-12)
    # and the per-alpha structure: HOTA = sqrt(DetA * AssA) at each alpha, DetA falls as alpha rises
    gt, res = tud
    frames = np.union1d(gt.frame, res.frame)
    h = hota_scores([gt.ids[gt.frame == f] for f in frames], [res.ids[res.frame == f] for f in frames],
                    [iou_matrix(gt.boxes[gt.frame == f], res.boxes[res.frame == f]) for f in frames])
    assert len(h.hota) == len(HOTA_ALPHAS) == 19
    np.testing.assert_allclose(h.hota, np.sqrt(h.deta * h.assa))
    assert (np.diff(h.deta) <= 0).all() and h.deta[0] > h.deta[-1]
    assert h.mean("hota") == pytest.approx(m.hota)
    np.testing.assert_array_equal(h.tp + h.fn, m.n_gt_boxes)
    np.testing.assert_array_equal(h.tp + h.fp, m.n_result_boxes)


def test_tud_campus_with_ignore_regions_equals_trackeval_with_distractors(tud):
    """gt track 3 and every 7th gt row flagged 0; TrackEval 1.3.0 (MotChallenge2DBox, MOT17, the same
    rows given class 8 = distractor) gives these HOTA, identity, FP and FN figures."""
    g, res = tud
    flag = np.ones(len(g))
    flag[g.ids == 3] = 0
    flag[np.arange(len(g)) % 7 == 0] = 0
    m = evaluate_tracks(MotTable.gt(g.frame, g.ids, g.boxes, flag=flag), res)
    assert m.hota == pytest.approx(0.4143622888182334, abs=1e-12)
    assert m.deta == pytest.approx(0.4366227549598685, abs=1e-12)
    assert m.assa == pytest.approx(0.3961726488421055, abs=1e-12)
    assert m.loca == pytest.approx(0.7740192855679432, abs=1e-12)
    assert m.idf1 == pytest.approx(0.6161137440758294, abs=1e-12)
    assert (m.fp, m.fn, m.n_gt_boxes, m.n_gt_tracks) == (13, 99, 254, 7)
    assert m.n_ignored == 54


# ------------------------------------------------------------------------------- small cases
def two_tracks(frames=6):
    return truth([(f, 1, 0, 0, 10, 10) for f in range(1, frames + 1)]
                 + [(f, 2, 100, 0, 10, 10) for f in range(1, frames + 1)])


def test_perfect_result_scores_one_everywhere():
    gt = two_tracks()
    res = results([(f, i + 10, *b) for f, i, *b in gt.values[:, :6]])
    m = evaluate_tracks(gt, res)
    assert (m.mota, m.motp, m.idf1, m.idp, m.idr, m.recall, m.precision) == (1, 1, 1, 1, 1, 1, 1)
    assert m.hota == pytest.approx(1) and m.deta == pytest.approx(1) and m.assa == pytest.approx(1)
    assert m.loca == pytest.approx(1)
    assert (m.fp, m.fn, m.id_switches, m.fragmentations, m.mt, m.pt, m.ml) == (0, 0, 0, 0, 2, 0, 0)


def test_one_id_change_is_one_id_switch_and_a_swap_is_two():
    gt = two_tracks()
    # gt 1 is followed by id 10, then from frame 4 by id 11; gt 2 by id 20 throughout
    rows = [(f, 10 if f <= 3 else 11, 0, 0, 10, 10) for f in range(1, 7)] + \
           [(f, 20, 100, 0, 10, 10) for f in range(1, 7)]
    m = evaluate_tracks(gt, results(rows))
    assert m.id_switches == 1
    assert (m.fp, m.fn, m.fragmentations) == (0, 0, 0)
    assert m.mota == pytest.approx(1 - 1 / 12)
    assert m.idf1 == pytest.approx(2 * 9 / 24)          # gt 1 keeps 3 of its 6 boxes under one identity
    assert m.n_result_tracks == 3
    # two result ids exchanged from frame 4 on: each gt track changes identity once
    swapped = [(f, (10 if f <= 3 else 20), 0, 0, 10, 10) for f in range(1, 7)] + \
              [(f, (20 if f <= 3 else 10), 100, 0, 10, 10) for f in range(1, 7)]
    assert evaluate_tracks(gt, results(swapped)).id_switches == 2


def test_result_boxes_on_ignored_gt_are_neither_hits_nor_false_and_ignored_gt_is_never_missed():
    gt = truth([(f, 1, 0, 0, 10, 10) for f in range(1, 5)]
               + [(f, 2, 100, 100, 10, 10, 0 if f in (2, 3) else 1) for f in range(1, 5)]
               + [(f, 3, 200, 200, 10, 10, 0) for f in range(1, 5)])          # wholly ignored track
    on_ignored = [(2, 20, 100, 100, 10, 10), (3, 20, 101, 100, 10, 10),    # IoU >= 0.5 with ignored boxes
                  (1, 30, 200, 200, 10, 10), (2, 30, 200, 201, 10, 10)]
    kept = [(f, 10, 0, 0, 10, 10) for f in range(1, 5)] + [(1, 20, 100, 100, 10, 10), (4, 20, 100, 100, 10, 10)] \
        + [(1, 40, 300, 300, 10, 10),            # nothing there: false
           (4, 50, 200, 200, 10, 3)]             # IoU 0.3 with an ignored box: not on it, so false
    with_boxes = evaluate_tracks(gt, results(kept + on_ignored))
    without = evaluate_tracks(gt, results(kept))
    assert (with_boxes.fp, with_boxes.fn) == (without.fp, without.fn) == (2, 0)
    assert with_boxes.n_ignored == 4 and without.n_ignored == 0
    assert (with_boxes.n_gt_tracks, with_boxes.n_gt_boxes) == (2, 6)
    # the same as evaluating only the counting gt rows against the results that are not on ignored ones
    counting = gt.select(gt.column("flag") == 1)
    plain = evaluate_tracks(counting, results(kept))
    for k in ("mota", "motp", "idf1", "idp", "idr", "recall", "precision", "hota", "deta", "assa", "loca",
              "fp", "fn", "id_switches", "fragmentations", "mt", "pt", "ml"):
        assert getattr(with_boxes, k) == getattr(plain, k), k


def test_hota_of_a_small_case_equals_its_hand_computed_value():
    # gt 1 over frames 1-4; result A on frames 1-2 (IoU 1), B on 3 (IoU 1) and 4 (IoU 0.72); C a false box
    gt = truth([(f, 1, 0, 0, 10, 10) for f in range(1, 5)])
    res = results([(1, 1, 0, 0, 10, 10), (2, 1, 0, 0, 10, 10), (3, 2, 0, 0, 10, 10), (4, 2, 0, 0, 10, 7.2),
                   (1, 3, 100, 100, 10, 10)])
    # alpha <= 0.70 (14 thresholds): TP 4, FN 0, FP 1 -> DetA 4/5; pairs (1,A) and (1,B) with 2 TPs
    #   each: A = 2 / (4 + 2 - 2) = 0.5 both, AssA 0.5; LocA = (1 + 1 + 1 + 0.72) / 4
    # alpha >= 0.75 (5 thresholds): frame 4 fails: TP 3, FN 1, FP 2 -> DetA 3/6;
    #   AssA = (2 * 2/(4+2-2) + 1 * 1/(4+2-1)) / 3 = 0.4; LocA 1
    m = evaluate_tracks(gt, res)
    assert m.deta == pytest.approx((14 * 0.8 + 5 * 0.5) / 19, abs=1e-12)
    assert m.assa == pytest.approx((14 * 0.5 + 5 * 0.4) / 19, abs=1e-12)
    assert m.loca == pytest.approx((14 * 0.93 + 5 * 1.0) / 19, abs=1e-12)
    assert m.hota == pytest.approx((14 * math.sqrt(0.8 * 0.5) + 5 * math.sqrt(0.5 * 0.4)) / 19, abs=1e-12)


def test_hota_matches_by_global_alignment_not_by_best_iou():
    # gt 1 over frames 1-4 followed by A; in frame 4 a stray B fits the box better (IoU 1) than A (0.78).
    # HOTA's matching maximises alignment x IoU: A (alignment 0.754 x 0.78) beats B (0.127 x 1.0).
    gt = truth([(f, 1, 0, 0, 10, 10) for f in range(1, 5)])
    res = results([(1, 1, 0, 0, 10, 10), (2, 1, 0, 0, 10, 10), (3, 1, 0, 0, 10, 10), (4, 1, 0, 0, 10, 7.8),
                   (4, 2, 0, 0, 10, 10)])
    frames = [1, 2, 3, 4]
    h = hota_scores([gt.ids[gt.frame == f] for f in frames], [res.ids[res.frame == f] for f in frames],
                    [iou_matrix(gt.boxes[gt.frame == f], res.boxes[res.frame == f]) for f in frames])
    low, high = HOTA_ALPHAS <= 0.78, HOTA_ALPHAS > 0.78
    assert low.sum() == 15 and high.sum() == 4
    # low alphas: A holds all 4 TPs (AssA 1), B is a FP; best-IoU matching would give AssA 0.5125
    np.testing.assert_allclose(h.assa[low], 1.0)
    np.testing.assert_allclose(h.deta[low], 0.8)
    # high alphas: frame 4's match fails: TP 3 (AssA 3/(4+4-3)), FN 1, FP 2
    np.testing.assert_allclose(h.assa[high], 0.6)
    np.testing.assert_allclose(h.deta[high], 0.5)
    assert h.mean("hota") == pytest.approx((15 * math.sqrt(0.8) + 4 * math.sqrt(0.3)) / 19, abs=1e-12)


def test_empty_results_and_empty_truth():
    gt = two_tracks(3)
    m = evaluate_tracks(gt, results([]))
    assert (m.fn, m.fp, m.recall, m.mota, m.idf1, m.hota, m.ml, m.n_result_tracks) == (6, 0, 0, 0, 0, 0, 2, 0)
    assert math.isnan(m.precision) and math.isnan(m.motp)
    e = evaluate_tracks(truth([]), results([(1, 1, 0, 0, 5, 5)]))
    assert (e.fp, e.fn, e.n_gt_tracks, e.hota) == (1, 0, 0, 0)
    assert math.isnan(e.mota) and math.isnan(e.recall)
    assert e.to_dict()["mota"] is None and e.to_dict()["fp"] == 1


def test_bad_input_is_a_clear_error():
    gt = two_tracks(2)
    with pytest.raises(ParameterError, match="iou 0"):
        evaluate_tracks(gt, results([]), iou=0)
    with pytest.raises(MotFormatError, match="results: id 7 appears 2 times in frame 1"):
        evaluate_tracks(gt, results([(1, 7, 0, 0, 10, 10), (1, 7, 50, 0, 10, 10)]))


def test_iou_threshold_decides_what_pairs():
    gt = truth([(1, 1, 0, 0, 10, 10)])
    res = results([(1, 5, 0, 0, 10, 6)])                 # IoU 0.6
    assert (evaluate_tracks(gt, res, iou=0.5).fp, evaluate_tracks(gt, res, iou=0.5).fn) == (0, 0)
    strict = evaluate_tracks(gt, res, iou=0.7)
    assert (strict.fp, strict.fn) == (1, 1)


# ------------------------------------------------------------------------------- sequence folders
def make_sequence(tmp_path: Path, *, length=6) -> Path:
    seq = tmp_path / "seq"
    seq.mkdir()
    write_seqinfo(seq, SeqInfo("seq", length, 200, 50))
    gt = truth([(f, 1, 0, 0, 10, 10) for f in range(1, 7)] + [(f, 2, 100, 0, 10, 10) for f in range(1, 7)]
               + [(1, 3, 150, 0, 2, 2, 0)])
    SequenceFolder(seq).write_gt(gt, [TrackInfo(1, "invariant"), TrackInfo(2, "variant"), TrackInfo(3, "variant")])
    # gt 1 followed throughout; gt 2 only in frames 1-3; a box on the ignored gt 3
    rows = [(f, 10, 0, 0, 10, 10) for f in range(1, 7)] + [(f, 20, 100, 0, 10, 10) for f in range(1, 4)] \
        + [(1, 30, 150, 0, 2, 2)]
    write_mot(seq / "results" / "tracks.txt", results(rows))
    return seq


def test_sequence_folder_with_orientation_breakdown(tmp_path):
    m = evaluate_sequence_tracks(make_sequence(tmp_path))
    assert (m.fn, m.fp, m.n_ignored, m.n_gt_tracks) == (3, 0, 1, 2)
    assert m.recall == pytest.approx(9 / 12)
    by = {o.orientation: o for o in m.by_orientation}
    assert set(by) == {"invariant", "variant"}
    assert (by["invariant"].n_gt_tracks, by["invariant"].n_gt_boxes, by["invariant"].recall, by["invariant"].idr) \
        == (1, 6, 1.0, 1.0)
    assert (by["variant"].n_gt_tracks, by["variant"].n_gt_boxes, by["variant"].recall, by["variant"].idr) \
        == (1, 6, 0.5, 0.5)
    # the parts add up to the whole: boxes, matched boxes and identity true positives
    assert sum(o.n_gt_boxes for o in m.by_orientation) == m.n_gt_boxes
    assert sum(o.recall * o.n_gt_boxes for o in m.by_orientation) == pytest.approx(m.recall * m.n_gt_boxes)
    assert sum(o.idr * o.n_gt_boxes for o in m.by_orientation) == pytest.approx(m.idr * m.n_gt_boxes)
    text = format_metrics(m)
    assert "HOTA" in text and "IDF1" in text and "variant" in text and "invariant" in text
    assert "75.0%" in text                                              # recall 9/12
    assert "1 result boxes on ignored gt left out" in text
    assert m.to_dict()["by_orientation"]["variant"]["recall"] == 0.5


def test_orientation_breakdown_on_tud_adds_up(tud):
    gt, res = tud
    m = evaluate_tracks(gt, res, orientation={1: "invariant", 2: "variant", 3: "variant", 4: "invariant"})
    by = {o.orientation: o for o in m.by_orientation}
    assert set(by) == {"invariant", "variant", "unlabelled"}
    assert sum(o.n_gt_tracks for o in m.by_orientation) == m.n_gt_tracks == 8
    assert sum(o.idr * o.n_gt_boxes for o in m.by_orientation) == pytest.approx(m.idr * m.n_gt_boxes)
    assert sum(o.recall * o.n_gt_boxes for o in m.by_orientation) == pytest.approx(m.recall * m.n_gt_boxes)
    assert evaluate_tracks(gt, res).by_orientation == ()


def test_format_metrics_shows_the_figures(tud):
    text = format_metrics(evaluate_tracks(*tud))
    lines = text.splitlines()
    assert lines[0].startswith("8 gt tracks (359 boxes), 13 result tracks (222 boxes) over 71 frames")
    assert "55.8%" in text and "52.6%" in text and "72.3%" in text and "39.1%" in text
    header = next(line for line in lines if "FP" in line).split()
    values = lines[lines.index(next(line for line in lines if "FP" in line)) + 1].split()
    assert dict(zip(header, values[1:])) == {"GT": "8", "MT": "1", "PT": "6", "ML": "1", "FP": "13", "FN": "150",
                                             "IDs": "7", "FM": "7"}


def test_sequence_errors_are_one_line_and_name_the_file(tmp_path):
    seq = make_sequence(tmp_path)
    res_file = seq / "results" / "tracks.txt"
    good = res_file.read_text()

    def error(exc_type=SlicetrackError) -> str:
        with pytest.raises(exc_type) as info:
            evaluate_sequence_tracks(seq)
        msg = str(info.value)
        assert "\n" not in msg
        return msg

    res_file.write_text(good + "7,10,0,0,10,10,1,-1,-1,-1\n")
    assert "tracks.txt" in (msg := error(SequenceError)) and "frame 7 outside 1..6" in msg
    res_file.write_text(good + "2,10,0,0,10,10,1,-1,-1,-1\n")
    assert "id 10 appears 2 times in frame 2" in error(MotFormatError)
    res_file.write_text(good.replace("1,10,0,0,10,10", "1,10,zero,0,10,10", 1))
    assert "tracks.txt:1" in error(MotFormatError)
    res_file.write_text("1,10,0,0,10,10,1,1,1\n")
    assert "9 columns" in error(MotFormatError)
    res_file.unlink()
    assert str(res_file) in (msg := error(SequenceError)) and "no such file" in msg
    (seq / "gt" / "gt.txt").unlink()
    assert "gt.txt: no such file" in error(SequenceError)
    with pytest.raises(SequenceError, match="no such folder"):
        evaluate_sequence_tracks(tmp_path / "nowhere")
