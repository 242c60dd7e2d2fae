"""MOT metrics of a tracker result against ground truth (``slicetrack evaluate tracks SEQ``).

Three families of figures, all at one IoU threshold (0.5 by default) on MOT boxes:

* CLEAR MOT (MOTA, MOTP, FP, FN, ID switches, fragmentations, MT/PT/ML, recall, precision) and the
  identity measures (IDF1, IDP, IDR) come from py-motmetrics (``motmetrics.MOTAccumulator`` and its
  metrics host), fed with the per-frame distance matrices built here: ``1 - IoU``, "do not pair"
  (NaN) where the IoU is below the threshold, exactly what ``motmetrics.distances.iou_matrix(...,
  max_iou=1 - iou)`` returns. We build the matrix ourselves because motmetrics 1.4.0's
  ``iou_matrix`` (and so ``utils.compare_to_groundtruth`` and ``preprocess.preprocessResult``)
  calls ``np.asfarray``, which NumPy 2.0 removed.
* HOTA, DetA, AssA, LocA follow TrackEval's ``trackeval.metrics.HOTA.eval_sequence`` (Luiten et
  al., IJCV 2021) step for step in :func:`hota_scores`: every value is the mean over the 19
  thresholds alpha = 0.05, 0.10, ..., 0.95, and each frame's matching is the Hungarian assignment
  maximising ``global alignment x IoU``. TrackEval itself is not a dependency: its wheel requires
  ``opencv-python``, which installs a second, Qt-carrying ``cv2`` over our
  ``opencv-python-headless`` (the two must never be installed together) and points
  ``QT_QPA_PLATFORM_PLUGIN_PATH`` at its own Qt plugins, which the PySide6 app cannot share.
* MOTP here is the mean IoU of the matched pairs (TrackEval's and the MOTChallenge tables'
  convention, higher is better), i.e. ``1 - motmetrics' motp`` (which is the mean ``1 - IoU``).

**Ignored ground truth.** Rows of ``gt`` with flag 0 (column 7: too small to count) are ignore
regions, as the distractor classes of MOT16/17: in each frame the result boxes are matched to *all*
gt boxes of the frame (Hungarian on ``1 - IoU`` with the same "do not pair" rule, motmetrics'
solver), each result box matched to a flag-0 box is removed, and then the flag-0 rows are removed.
What is left is evaluated. A result box on an ignore region is so neither a true nor a false
positive, and an ignore region is never a miss. This is ``motmetrics.preprocess.preprocessResult``
and TrackEval's MOT17 preprocessing with "flag 0" in the place of "distractor class" (both only
drop flag-0 gt rows of the counting class, which would leave a box on them a false positive).

**Against TrackEval** (checked with TrackEval 1.3.0 on the MOT17 pipeline, flag-0 rows given to it
as distractor class 8): HOTA, DetA, AssA, LocA, IDF1/IDP/IDR, FP and FN agree to rounding. The
CLEAR figures follow py-motmetrics where the two libraries differ by definition: MT is ``>= 80 %``
tracked (TrackEval ``> 80 %``); a fragmentation is counted only between a gt track's own boxes
(TrackEval also counts frames where the gt box is absent, e.g. ignored); a match is carried on
across frames where its gt box is absent (TrackEval only from the frame just before), which can
change ID switches and, through the matching, MOTA and MOTP a little.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slicetrack.datasets.mot import MotTable
from slicetrack.errors import MotFormatError, ParameterError, SequenceError
from slicetrack.geometry.boxes import iou_matrix

__all__ = ["TrackMetrics", "OrientationMetrics", "HotaScores", "HOTA_ALPHAS", "hota_scores",
           "evaluate_tracks", "evaluate_sequence_tracks", "format_metrics"]

#: TrackEval's ``HOTA.array_labels``: the 19 localisation thresholds alpha HOTA is averaged over.
HOTA_ALPHAS = np.arange(0.05, 0.99, 0.05)
_EPS = np.finfo(float).eps


# ---------------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class OrientationMetrics:
    """Figures restricted to the gt tracks of one orientation (``gt/tracks.csv``).

    Only figures that are defined by the gt tracks alone: recall (CLEAR MOT matching) and IDR (the
    global identity matching). Precision, IDP and IDF1 would need each result track to be given an
    orientation too, which a restriction to gt tracks does not do.

    Attributes
    ----------
    orientation : str
        ``"invariant"``, ``"variant"`` or ``"unlabelled"`` (a gt id with no orientation).
    n_gt_tracks, n_gt_boxes : int
        Counting gt tracks and boxes of this orientation.
    recall : float
        Matched gt boxes / gt boxes.
    idr : float
        Identity true positives / gt boxes (the global IDF1 matching, computed on all tracks).
    """

    orientation: str
    n_gt_tracks: int
    n_gt_boxes: int
    recall: float
    idr: float


@dataclass(frozen=True)
class TrackMetrics:
    """MOT figures of one sequence. Ratios are fractions in [0, 1] (MOTA may be negative); a ratio
    with an empty denominator is NaN.

    Attributes
    ----------
    mota, motp : float
        CLEAR MOT accuracy ``1 - (fn + fp + id_switches) / n_gt_boxes``; MOTP is the mean IoU of the
        matched pairs (higher is better; py-motmetrics reports ``1 - motp``).
    idf1, idp, idr : float
        Identity F1, precision and recall (Ristani et al. 2016).
    recall, precision : float
        Of the CLEAR MOT matching.
    hota, deta, assa, loca : float
        HOTA and its detection, association and localisation parts, each the mean over
        :data:`HOTA_ALPHAS` (so independent of ``iou``, which only decides what lies on an ignore
        region, as in TrackEval).
    mt, pt, ml : int
        Gt tracks mostly tracked (>= 80 % of their boxes matched), partially, mostly lost (< 20 %).
    fp, fn, id_switches, fragmentations : int
    n_frames : int
        Frames holding a gt or a result box.
    n_gt_tracks, n_gt_boxes : int
        Counting (flag 1) gt tracks and boxes.
    n_result_tracks, n_result_boxes : int
        Distinct ids and rows of the results, as given.
    n_ignored : int
        Result boxes dropped because they lie on an ignored (flag 0) gt box.
    iou : float
        The matching threshold.
    by_orientation : tuple of OrientationMetrics
        Empty unless orientations of the gt tracks were given.
    """

    mota: float
    motp: float
    idf1: float
    idp: float
    idr: float
    recall: float
    precision: float
    hota: float
    deta: float
    assa: float
    loca: float
    mt: int
    pt: int
    ml: int
    fp: int
    fn: int
    id_switches: int
    fragmentations: int
    n_frames: int
    n_gt_tracks: int
    n_gt_boxes: int
    n_result_tracks: int
    n_result_boxes: int
    n_ignored: int
    iou: float = 0.5
    by_orientation: tuple[OrientationMetrics, ...] = field(default=())

    def to_dict(self) -> dict:
        """Plain ``int``/``float`` values, NaN as None, ``by_orientation`` keyed by orientation:
        ready for ``json.dumps``."""
        out: dict = {}
        for k, v in self.__dict__.items():
            if k == "by_orientation":
                out[k] = {o.orientation: {kk: _plain(vv) for kk, vv in o.__dict__.items() if kk != "orientation"}
                          for o in v}
            else:
                out[k] = _plain(v)
        return out


def _plain(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return None if math.isnan(v) else float(v)
    return v


# ---------------------------------------------------------------------------------------- HOTA
@dataclass(frozen=True, eq=False)
class HotaScores:
    """HOTA and its parts at each threshold of :data:`HOTA_ALPHAS` (arrays of shape (19,)), as
    TrackEval's ``HOTA.eval_sequence`` returns them; the summary figure of each is its mean."""

    hota: np.ndarray
    deta: np.ndarray
    assa: np.ndarray
    loca: np.ndarray
    detre: np.ndarray
    detpr: np.ndarray
    assre: np.ndarray
    asspr: np.ndarray
    tp: np.ndarray
    fn: np.ndarray
    fp: np.ndarray

    def mean(self, name: str) -> float:
        """Mean of one field over the thresholds (``mean("hota")`` is the HOTA of a table)."""
        return float(np.mean(getattr(self, name)))


def hota_scores(gt_ids: Sequence[np.ndarray], result_ids: Sequence[np.ndarray],
                similarity: Sequence[np.ndarray]) -> HotaScores:
    """HOTA of one sequence, following ``trackeval.metrics.HOTA.eval_sequence`` (TrackEval 1.3).

    Parameters
    ----------
    gt_ids, result_ids : sequence over frames of (g_t,) and (r_t,) int
        The ids present in each frame, each id at most once per frame. Ids are arbitrary integers.
    similarity : sequence over frames of (g_t, r_t) float
        IoU of each gt box with each result box of the frame.

    Returns
    -------
    HotaScores

    Notes
    -----
    As in TrackEval, with ``S_t`` a frame's similarity matrix:

    1. Over all frames, accumulate for each (gt id, result id) pair the "soft" co-occurrence
       ``S / (row sum + column sum - S)`` and count the boxes of each id; the global alignment of a
       pair is ``A = C / (n_gt + n_res - C)``.
    2. In each frame, the Hungarian assignment maximising ``A * S``; a pair of it is a true positive
       at threshold alpha when ``S >= alpha`` (minus machine epsilon). Unmatched boxes are FN/FP.
    3. Per alpha: ``DetA = TP / (TP + FN + FP)``; with ``M`` the number of TP frames of each pair,
       ``AssA = sum(M * M / (n_gt + n_res - M)) / TP`` (AssRe, AssPr with ``n_gt``, ``n_res``);
       ``LocA`` the mean similarity of the TPs; ``HOTA = sqrt(DetA * AssA)``.

    Counts of pairs are kept sparse (TrackEval keeps dense id x id matrices per threshold); the
    inputs of every assignment are computed with the same floating-point operations in the same
    order as TrackEval, so the matchings are the same.
    """
    from scipy.optimize import linear_sum_assignment

    n_a = len(HOTA_ALPHAS)
    gt_ids = [np.asarray(g, dtype=np.int64).reshape(-1) for g in gt_ids]
    result_ids = [np.asarray(r, dtype=np.int64).reshape(-1) for r in result_ids]
    if not len(gt_ids) == len(result_ids) == len(similarity):
        raise ParameterError(f"hota_scores: {len(gt_ids)} gt frames, {len(result_ids)} result frames and "
                             f"{len(similarity)} similarity matrices: must be equal")
    sims = [np.asarray(s, dtype=np.float64).reshape(len(g), len(r)) for g, r, s in zip(gt_ids, result_ids, similarity)]
    n_gt_dets = sum(len(g) for g in gt_ids)
    n_res_dets = sum(len(r) for r in result_ids)
    zeros = np.zeros(n_a)
    if n_res_dets == 0 or n_gt_dets == 0:
        # TrackEval's early returns: nothing matches; LocA is defined as 1
        fn = np.full(n_a, float(n_gt_dets)) if n_res_dets == 0 else zeros.copy()
        fp = np.full(n_a, float(n_res_dets)) if n_res_dets and n_gt_dets == 0 else zeros.copy()
        return _hota_final(zeros.copy(), fn, fp, np.ones(n_a), zeros.copy(), zeros.copy(), zeros.copy())

    # contiguous indices 0..G-1 and 0..R-1 (TrackEval relabels the same way)
    ug, g_inv = np.unique(np.concatenate(gt_ids), return_inverse=True)
    ur, r_inv = np.unique(np.concatenate(result_ids), return_inverse=True)
    n_g, n_r = len(ug), len(ur)
    g_split = np.split(g_inv, np.cumsum([len(g) for g in gt_ids])[:-1])
    r_split = np.split(r_inv, np.cumsum([len(r) for r in result_ids])[:-1])

    # 1. global alignment, from the soft co-occurrence of every pair that ever overlaps
    gt_count = np.bincount(g_inv, minlength=n_g).astype(float)
    res_count = np.bincount(r_inv, minlength=n_r).astype(float)
    keys, vals = [], []
    for g, r, s in zip(g_split, r_split, sims):
        if not s.size:
            continue
        denom = s.sum(0)[np.newaxis, :] + s.sum(1)[:, np.newaxis] - s
        sim_iou = np.zeros_like(s)
        mask = denom > 0 + _EPS
        sim_iou[mask] = s[mask] / denom[mask]
        rows, cols = np.nonzero(s)          # every pair that overlaps somewhere gets a key
        keys.append(g[rows] * n_r + r[cols])
        vals.append(sim_iou[rows, cols])
    pair_keys, pair_inv = np.unique(np.concatenate(keys) if keys else np.zeros(0, np.int64), return_inverse=True)
    potential = np.bincount(pair_inv, weights=np.concatenate(vals) if vals else None, minlength=len(pair_keys))
    pg, pr = pair_keys // n_r, pair_keys % n_r
    alignment = potential / (gt_count[pg] + res_count[pr] - potential)

    # 2. per frame, the matching that maximises alignment x similarity
    tp, fn, fp, loc = zeros.copy(), zeros.copy(), zeros.copy(), zeros.copy()
    m_alpha, m_key = [], []
    for g, r, s in zip(g_split, r_split, sims):
        if len(g) == 0:
            fp += len(r)
            continue
        if len(r) == 0:
            fn += len(g)
            continue
        # alignment x similarity; a pair that never overlaps has similarity 0 here, so score 0
        score = np.zeros_like(s)
        rows, cols = np.nonzero(s)
        score[rows, cols] = alignment[np.searchsorted(pair_keys, g[rows] * n_r + r[cols])] * s[rows, cols]
        rows, cols = linear_sum_assignment(-score)
        ms = s[rows, cols]
        ok = ms[np.newaxis, :] >= HOTA_ALPHAS[:, np.newaxis] - _EPS       # (19, k)
        n_match = ok.sum(1)
        tp += n_match
        fn += len(g) - n_match
        fp += len(r) - n_match
        loc += (ok * ms[np.newaxis, :]).sum(1)
        a_idx, k_idx = np.nonzero(ok)
        m_alpha.append(a_idx)
        m_key.append(g[rows[k_idx]] * n_r + r[cols[k_idx]])

    # 3. association per alpha from the TP count of each pair
    assa, assre, asspr = zeros.copy(), zeros.copy(), zeros.copy()
    if m_alpha:
        a_all, k_all = np.concatenate(m_alpha), np.concatenate(m_key)
        uk, cnt = np.unique(a_all * (n_g * n_r) + k_all, return_counts=True)
        a_of, pair = uk // (n_g * n_r), uk % (n_g * n_r)
        gc, rc = gt_count[pair // n_r], res_count[pair % n_r]
        cnt = cnt.astype(float)
        per_tp = lambda part: np.bincount(a_of, weights=cnt * part, minlength=n_a) / np.maximum(1, tp)  # noqa: E731
        assa = per_tp(cnt / np.maximum(1, gc + rc - cnt))
        assre = per_tp(cnt / np.maximum(1, gc))
        asspr = per_tp(cnt / np.maximum(1, rc))
    loca = np.maximum(1e-10, loc) / np.maximum(1e-10, tp)
    return _hota_final(tp, fn, fp, loca, assa, assre, asspr)


def _hota_final(tp, fn, fp, loca, assa, assre, asspr) -> HotaScores:
    """TrackEval's ``HOTA._compute_final_fields``."""
    deta = tp / np.maximum(1, tp + fn + fp)
    return HotaScores(hota=np.sqrt(deta * assa), deta=deta, assa=assa, loca=loca,
                      detre=tp / np.maximum(1, tp + fn), detpr=tp / np.maximum(1, tp + fp),
                      assre=assre, asspr=asspr, tp=tp, fn=fn, fp=fp)


# ---------------------------------------------------------------------------------------- evaluation
@dataclass(frozen=True, eq=False)
class _Frames:
    """The rows of a table grouped by frame: ``frames`` (F,), and ``rows[i]`` the row indices of
    ``frames[i]`` (in file order)."""

    frames: np.ndarray
    rows: list[np.ndarray]

    @classmethod
    def of(cls, table: MotTable, frames: np.ndarray) -> "_Frames":
        f = table.frame
        order = np.argsort(f, kind="stable")
        fs = f[order]
        lo, hi = np.searchsorted(fs, frames, "left"), np.searchsorted(fs, frames, "right")
        return cls(frames, [order[a:b] for a, b in zip(lo, hi)])


def _check_unique(table: MotTable, what: str) -> None:
    if not len(table):
        return
    key = np.stack([table.frame, table.ids], axis=1)
    u, counts = np.unique(key, axis=0, return_counts=True)
    if (counts > 1).any():
        f, i = u[np.argmax(counts > 1)]
        raise MotFormatError(f"{what}: id {i} appears {counts.max()} times in frame {f}; an id has one box a frame")


def _distances(gt_boxes: np.ndarray, res_boxes: np.ndarray, iou: float) -> tuple[np.ndarray, np.ndarray]:
    """IoU and motmetrics' distance ``1 - IoU``, NaN (do not pair) where ``1 - IoU > 1 - iou``."""
    ov = iou_matrix(gt_boxes, res_boxes)
    d = 1.0 - ov
    d[d > 1.0 - iou] = np.nan
    return ov, d


def evaluate_tracks(gt: MotTable, results: MotTable, *, iou: float = 0.5,
                    orientation: Mapping[int, str] | None = None) -> TrackMetrics:
    """CLEAR MOT, identity and HOTA figures of tracker results against ground truth.

    Parameters
    ----------
    gt : MotTable
        Ground truth, 9 columns (``flag`` column) or 10 (MOT15: column 7, ``conf``, is the flag;
        1 in MOT15 files). Rows with flag 0 are ignore regions (module docstring).
    results : MotTable
        Tracker output (any layout; the confidence column is not used).
    iou : float
        A gt and a result box may pair when their IoU is at least this (0 < iou <= 1).
    orientation : mapping gt id -> orientation, optional
        Fills :attr:`TrackMetrics.by_orientation` (ids not in it count as ``"unlabelled"``).

    Returns
    -------
    TrackMetrics

    Raises
    ------
    ParameterError
        ``iou`` out of range.
    MotFormatError
        An id appears twice in one frame of ``gt`` or ``results``.
    """
    return _evaluate(gt, results, iou=iou, orientation=orientation, gt_name="gt", res_name="results")


def _evaluate(gt: MotTable, results: MotTable, *, iou: float, orientation: Mapping[int, str] | None,
              gt_name: str, res_name: str) -> TrackMetrics:
    import motmetrics as mm

    if isinstance(iou, bool) or not isinstance(iou, (int, float)) or not 0 < iou <= 1:
        raise ParameterError(f"iou {iou!r}: must be a number in (0, 1]")
    _check_unique(gt, gt_name)
    _check_unique(results, res_name)
    flag = gt.values[:, 6]                       # "flag" (9 columns) or "conf" (MOT15 gt)
    frames = np.union1d(np.unique(gt.frame), np.unique(results.frame))
    gf, rf = _Frames.of(gt, frames), _Frames.of(results, frames)

    acc = mm.MOTAccumulator()
    hota_g, hota_r, hota_s = [], [], []
    n_ignored = 0
    for f, gi, ri in zip(frames, gf.rows, rf.rows):
        ignore = flag[gi] == 0
        if ignore.any() and len(ri):
            # drop the result boxes that the per-frame matching to *all* gt boxes puts on an ignore region
            _, d_all = _distances(gt.boxes[gi], results.boxes[ri], iou)
            rows, cols = mm.lap.linear_sum_assignment(d_all)
            on_ignored = cols[ignore[rows]]
            n_ignored += len(on_ignored)
            ri = np.delete(ri, on_ignored)
        gi = gi[~ignore]
        ov, d = _distances(gt.boxes[gi], results.boxes[ri], iou)
        acc.update(gt.ids[gi], results.ids[ri], d, frameid=int(f))
        hota_g.append(gt.ids[gi])
        hota_r.append(results.ids[ri])
        hota_s.append(ov)

    names = ["idf1", "idp", "idr", "recall", "precision", "num_unique_objects", "mostly_tracked",
             "partially_tracked", "mostly_lost", "num_false_positives", "num_misses", "num_switches",
             "num_fragmentations", "mota", "motp", "num_objects", "num_frames"]
    mh = mm.metrics.create()
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)     # 0/0 ratios of empty inputs: NaN
        s = mh.compute(acc, metrics=names + (["id_global_assignment"] if orientation is not None else []),
                       return_dataframe=False, return_cached=orientation is not None)
    h = hota_scores(hota_g, hota_r, hota_s)
    n_gt_boxes = int(s["num_objects"])

    def ratio(x) -> float:
        x = float(x)
        return x if math.isfinite(x) else math.nan

    return TrackMetrics(
        mota=ratio(s["mota"]) if n_gt_boxes else math.nan, motp=1.0 - ratio(s["motp"]),
        idf1=ratio(s["idf1"]), idp=ratio(s["idp"]), idr=ratio(s["idr"]),
        recall=ratio(s["recall"]), precision=ratio(s["precision"]),
        hota=h.mean("hota"), deta=h.mean("deta"), assa=h.mean("assa"), loca=h.mean("loca"),
        mt=int(s["mostly_tracked"]), pt=int(s["partially_tracked"]), ml=int(s["mostly_lost"]),
        fp=int(s["num_false_positives"]), fn=int(s["num_misses"]), id_switches=int(s["num_switches"]),
        fragmentations=int(s["num_fragmentations"]), n_frames=len(frames),
        n_gt_tracks=int(s["num_unique_objects"]), n_gt_boxes=n_gt_boxes,
        n_result_tracks=len(np.unique(results.ids)), n_result_boxes=len(results), n_ignored=n_ignored,
        iou=float(iou),
        by_orientation=() if orientation is None else _by_orientation(acc, s["id_global_assignment"], orientation),
    )


def _by_orientation(acc, assignment: dict, orientation: Mapping[int, str]) -> tuple[OrientationMetrics, ...]:
    """Recall and IDR of each orientation's gt tracks, from the accumulator's events and the
    library's global identity assignment (its rows are the gt ids in ascending order)."""
    ev = acc.mot_events
    oid = ev["OId"].to_numpy(dtype=float)
    typ = ev["Type"].to_numpy().astype(str)
    has = ~np.isnan(oid)
    oids = np.unique(oid[has]).astype(np.int64)
    if not len(oids):
        return ()
    idx = np.searchsorted(oids, oid[has].astype(np.int64))
    t = typ[has]
    matched = np.bincount(idx, weights=np.isin(t, ("MATCH", "SWITCH")), minlength=len(oids))
    boxes = np.bincount(idx, weights=np.isin(t, ("MATCH", "SWITCH", "MISS")), minlength=len(oids))
    # identity true positives of each gt track: its box count minus its IDFN under the assignment
    fnm, rids, cids = assignment["fnmatrix"], assignment["rids"], assignment["cids"]
    idtp = np.zeros(len(oids))
    for r, c in zip(rids, cids):
        if r < len(oids):
            idtp[r] = boxes[r] - fnm[r, c]
    label = np.array([orientation.get(int(i)) or "unlabelled" for i in oids])
    out = []
    for name in sorted(set(label.tolist()), key=lambda o: ({"invariant": 0, "variant": 1}.get(o, 2), o)):
        m = label == name
        n = float(boxes[m].sum())
        out.append(OrientationMetrics(name, int(m.sum()), int(n), float(matched[m].sum() / n) if n else math.nan,
                                      float(idtp[m].sum() / n) if n else math.nan))
    return tuple(out)


def evaluate_sequence_tracks(seq_path: str | Path, *, iou: float = 0.5) -> TrackMetrics:
    """Evaluate ``SEQ/results/tracks.txt`` against ``SEQ/gt/gt.txt`` (with the orientation breakdown
    of ``SEQ/gt/tracks.csv`` when it exists).

    Raises
    ------
    SequenceError
        Not a sequence folder, a file missing, a frame outside ``1..seqLength``.
    MotFormatError
        A malformed file (naming the file and line), results not in the 10-column layout, an id
        twice in a frame.
    """
    from slicetrack.datasets.sequence import SequenceFolder

    folder = SequenceFolder(seq_path)
    gt_path, res_path = folder.path / "gt" / "gt.txt", folder.path / "results" / "tracks.txt"
    if not gt_path.is_file():
        raise SequenceError(f"{gt_path}: no such file (no ground truth to evaluate against)")
    if not res_path.is_file():
        raise SequenceError(f"{res_path}: no such file (no tracker results to evaluate)")
    gt, results = folder.read_gt(), folder.read_results()
    if len(results) and results.layout != 10:
        raise MotFormatError(f"{res_path}: {results.layout} columns, tracker results have 10")
    for table, path in ((gt, gt_path), (results, res_path)):
        if len(table) and table.frame.max() > folder.frames:
            raise SequenceError(f"{path}: frame {table.frame.max()} outside 1..{folder.frames} (seqinfo.ini)")
    orientation = None
    if (folder.path / "gt" / "tracks.csv").exists():
        orientation = {t.id: t.orientation for t in folder.read_tracks()}
    return _evaluate(gt, results, iou=iou, orientation=orientation, gt_name=str(gt_path), res_name=str(res_path))


# ---------------------------------------------------------------------------------------- report
def _pct(x: float) -> str:
    return "-" if x is None or math.isnan(x) else f"{100 * x:.1f}%"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], indent: str = "  ") -> list[str]:
    w = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    fmt = lambda cells: indent + "  ".join(c.rjust(n) if i else c.ljust(n)  # noqa: E731
                                           for i, (c, n) in enumerate(zip(cells, w))).rstrip()
    return [fmt(header), *(fmt(r) for r in rows)]


def format_metrics(m: TrackMetrics) -> str:
    """A readable report of :class:`TrackMetrics`: a few lines with small tables.

    Percentages are of the ratios; MOTP is the mean IoU of the matches.
    """
    lines = [f"{m.n_gt_tracks} gt tracks ({m.n_gt_boxes} boxes), {m.n_result_tracks} result tracks "
             f"({m.n_result_boxes} boxes) over {m.n_frames} frames; IoU >= {m.iou:g}"
             + (f"; {m.n_ignored} result boxes on ignored gt left out" if m.n_ignored else "")]
    lines += _table(["", "HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1", "IDP", "IDR", "Rcll", "Prcn"],
                    [["all", *map(_pct, (m.hota, m.deta, m.assa, m.loca, m.mota, m.motp, m.idf1, m.idp, m.idr,
                                         m.recall, m.precision))]])
    lines += _table(["", "GT", "MT", "PT", "ML", "FP", "FN", "IDs", "FM"],
                    [["all", *map(str, (m.n_gt_tracks, m.mt, m.pt, m.ml, m.fp, m.fn, m.id_switches,
                                        m.fragmentations))]])
    if m.by_orientation:
        lines.append("by gt orientation (recall and identity recall of those gt tracks):")
        lines += _table(["", "GT", "boxes", "Rcll", "IDR"],
                        [[o.orientation, str(o.n_gt_tracks), str(o.n_gt_boxes), _pct(o.recall), _pct(o.idr)]
                         for o in m.by_orientation])
    return "\n".join(lines)
