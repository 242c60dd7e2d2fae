"""Training the MDP tracker: ``slicetrack train tracker`` (paper 5.2.3, 5.3.1, 5.4.4).

1. **Thresholds from the training data** (stored with how they were found): ``e0`` from the
   forward-backward errors of LK steps along the gt tracks, ``e1`` from the area changes of
   invariant gt tracks, ``e2`` from those of variant ones, ``T`` from the lengths of the runs of
   frames in which no proposal finds a gt ingredient.
2. **Positive SVM** (eq. 4): proposals with IoU >= 0.5 with a counting gt box are positive, those
   with IoU <= 0.2 with every gt box negative; a linear soft-margin SVM (scikit-learn's LinearSVC,
   hinge loss) on the 6 values.
3. **Offline SVM** (eq. 6-8): first fitted on pairs taken from the gt tracks (an ingredient whose gt
   box and templates are known, and the proposals near it a few frames later: the one on the same
   gt track positive, the others negative); then the mistake-driven loop of 5.4.4: the MDP follows
   its policy over every training sequence, every wrong association (a negative example) and every
   missed one where the right proposal was there (a positive example) joins the training
   collection, and the SVM is fitted again after each sequence, until a pass makes no mistake or
   ``max_pass`` passes are done (MDP_Tracking: 2).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slicetrack import __version__
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.datasets.sidecars import Proposals
from slicetrack.detection.mdp import AssociationEvent, MDPTracker, TrackerModel, TrackerParams, area_change
from slicetrack.detection.mdp import _Target  # the tracker's own bookkeeping of an ingredient
from slicetrack.detection.mdp_features import ASSOCIATION_DIM, association_features, positive_features
from slicetrack.detection.template_tracker import LKParams, TemplateTracker
from slicetrack.errors import ParameterError, SequenceError
from slicetrack.geometry.boxes import iou_matrix

__all__ = ["TrackerTrainingParams", "TrainingSequence", "train_tracker", "fit_linear_svm"]


@dataclass(frozen=True)
class TrackerTrainingParams:
    """How the tracker is trained.

    Parameters
    ----------
    positive_iou, negative_iou : float
        Proposal labels of the Positive SVM (MDP_Tracking: 0.5 and 0.2).
    C : float
        Soft-margin weight (Phi of eq. 8).
    max_pass : int
        Passes of the mistake-driven loop over the training sequences.
    fb_quantile, area_quantile, gap_quantile : float
        Quantiles of the training data that set e0, e1 / e2 and T.
    bootstrap_gaps : tuple of int
        Gaps (frames) of the pairs the Offline SVM is first fitted on.
    bootstrap_every : int
        Every n-th frame of each gt track gives bootstrap pairs.
    positive_recall : float
        The Positive SVM's threshold for each orientation is lowered (never raised) until it
        accepts this share of that orientation's true training proposals in every size band
        (:data:`POSITIVE_BANDS`).
    K : int
        Templates kept (MDP_Tracking: 10).
    seed : int
    """

    positive_iou: float = 0.5
    negative_iou: float = 0.2
    C: float = 1.0
    max_pass: int = 2
    fb_quantile: float = 0.99
    area_quantile: float = 0.99
    gap_quantile: float = 0.95
    bootstrap_gaps: tuple[int, ...] = (1, 2, 3)
    bootstrap_every: int = 2
    positive_recall: float = 0.95
    K: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 < self.negative_iou < self.positive_iou <= 1:
            raise ParameterError(f"need 0 < negative_iou < positive_iou <= 1, got {self.negative_iou}, "
                                 f"{self.positive_iou}")
        if self.max_pass < 0 or self.C <= 0 or self.bootstrap_every < 1 or self.K < 2:
            raise ParameterError("max_pass >= 0, C > 0, bootstrap_every >= 1 and K >= 2 are required")
        for q in (self.fb_quantile, self.area_quantile, self.gap_quantile):
            if not 0.5 <= q <= 1:
                raise ParameterError(f"quantile {q} outside [0.5, 1]")


@dataclass(frozen=True, eq=False)
class TrainingSequence:
    """A labelled sequence and its proposals.

    Attributes
    ----------
    folder : SequenceFolder
    proposals : Proposals
    """

    folder: SequenceFolder
    proposals: Proposals


class _Truth:
    """gt of one sequence by frame and by track."""

    def __init__(self, folder: SequenceFolder) -> None:
        if not folder.has_gt():
            raise SequenceError(f"{folder.path}: no gt/gt.txt to train the tracker on")
        gt = folder.read_gt()
        tracks = {t.id: t for t in folder.read_tracks()} if (folder.path / "gt" / "tracks.csv").exists() else {}
        self.frame = gt.frame
        self.ids = gt.ids
        self.boxes = gt.boxes.copy()
        self.flag = gt.column("flag").astype(int)
        self.variant = {i: getattr(tracks.get(i), "orientation", "invariant") == "variant"
                        for i in np.unique(self.ids).tolist()}
        self.by_track: dict[int, dict[int, np.ndarray]] = {}
        for f, i, b in zip(self.frame.tolist(), self.ids.tolist(), self.boxes):
            self.by_track.setdefault(i, {})[f] = b

    def in_frame(self, f: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.frame == f
        return self.ids[m], self.boxes[m], self.flag[m]


def fit_linear_svm(x: np.ndarray, y: np.ndarray, *, C: float, balanced: bool, seed: int) -> tuple[np.ndarray, float]:
    """A linear soft-margin SVM (eq. 8, hinge loss): ``(w, b)``.

    Parameters
    ----------
    x : (n, d)
    y : (n,) in {-1, +1}
    """
    from sklearn.svm import LinearSVC

    y = np.asarray(y)
    if len(np.unique(y)) < 2:
        raise ParameterError(f"cannot fit an SVM on {len(y)} examples of one class only")
    svm = LinearSVC(C=C, loss="hinge", dual=True, class_weight="balanced" if balanced else None,
                    max_iter=20000, random_state=seed)
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        svm.fit(np.asarray(x, dtype=np.float64), y)
    return svm.coef_[0].astype(np.float64), float(svm.intercept_[0])


def _by_frame(props: Proposals):
    order = np.argsort(props.frame, kind="stable")
    fr = np.asarray(props.frame)[order]
    boxes, scores = np.asarray(props.boxes)[order], np.asarray(props.scores)[order]
    variant = np.array([props.orientation[i] == "variant" for i in order], bool)
    return fr, boxes, scores, variant


def _thresholds(seqs: list[TrainingSequence], truths: list[_Truth], tp: TrackerTrainingParams,
                lk: TemplateTracker, progress) -> tuple[dict, dict]:
    """e0, e1, e2, T from the training data, and how each was found."""
    fb_all, inv_changes, var_changes, gaps = [], [], [], []
    for s, truth in zip(seqs, truths):
        fr, boxes, _, _ = _by_frame(s.proposals)
        prev = None
        frames = sorted(set(truth.frame.tolist()))
        for f in range(1, s.folder.frames + 1):
            if f not in frames and f - 1 not in frames:
                prev = None
                continue
            raw = s.folder.read_image(f)
            cur = lk.prepare(raw)
            if prev is not None:
                for tid, track in truth.by_track.items():
                    if f - 1 in track and f in track:
                        step = lk.step_prepared(prev, cur, raw, tuple(track[f - 1]))
                        if step.ok and np.isfinite(step.fb_error):
                            fb_all.append(step.fb_error)
            prev = cur
        for tid, track in truth.by_track.items():
            fs = sorted(track)
            areas = [float(track[f][2] * track[f][3]) for f in fs]
            for k in range(1, len(areas)):
                ch = area_change(areas[max(0, k - tp.K + 1):k + 1])
                (var_changes if truth.variant[tid] else inv_changes).append(ch)
            # runs of frames in which no proposal finds this gt ingredient
            run = 0
            for f in fs:
                sel = fr == f
                hit = bool(sel.any()) and iou_matrix(track[f][None], boxes[sel]).max() >= tp.positive_iou
                if hit:
                    if run:
                        gaps.append(run)
                    run = 0
                else:
                    run += 1
        if progress:
            progress("thresholds", seqs.index(s) + 1, len(seqs))
    lk_max = lk.params.fb_max
    e0 = float(np.clip(np.quantile(fb_all, tp.fb_quantile) * 1.5, 1.0, lk_max)) if fb_all else lk_max
    e1 = float(max(np.quantile(inv_changes, tp.area_quantile) * 1.5, 0.1)) if inv_changes else 0.25
    e2 = float(np.quantile(var_changes, 1 - tp.area_quantile) * 0.5) if var_changes else 0.0
    T = int(np.clip(np.ceil(np.quantile(gaps, tp.gap_quantile)), 1, 10)) if gaps else 2
    how = {"e0": f"1.5 x the {tp.fb_quantile} quantile of {len(fb_all)} FB errors of LK steps along gt tracks, "
                 f"at most LK's fb_max {lk_max}",
           "e1": f"1.5 x the {tp.area_quantile} quantile of {len(inv_changes)} relative area changes of invariant "
                 "gt tracks (at least 0.1)",
           "e2": f"0.5 x the {1 - tp.area_quantile:.3g} quantile of {len(var_changes)} relative area changes of "
                 "variant gt tracks",
           "T": f"the {tp.gap_quantile} quantile of {len(gaps)} runs of frames without a proposal on a gt "
                "ingredient (1..10)"}
    return {"e0": e0, "e1": e1, "e2": e2, "T": T, "K": tp.K}, how


def _positive_examples(seqs, truths, tp: TrackerTrainingParams, max_size, max_score):
    xs, ys = [], []
    for s, truth in zip(seqs, truths):
        fr, boxes, scores, variant = _by_frame(s.proposals)
        info = s.folder.info
        for f in np.unique(fr):
            sel = fr == f
            ids, gb, flag = truth.in_frame(int(f))
            if len(gb):
                ov = iou_matrix(boxes[sel], gb)
                best_count = np.where(flag[None, :] == 1, ov, 0).max(axis=1)
                best_any = ov.max(axis=1)
            else:
                best_count = best_any = np.zeros(int(sel.sum()))
            y = np.where(best_count >= tp.positive_iou, 1, np.where(best_any <= tp.negative_iou, -1, 0))
            keep = y != 0
            v = positive_features(boxes[sel][keep], scores[sel][keep], variant[sel][keep],
                                  image_size=(info.width, info.height), max_size=max_size, max_score=max_score)
            xs.append(v)
            ys.append(y[keep])
    return np.concatenate(xs) if xs else np.zeros((0, 6)), np.concatenate(ys) if ys else np.zeros(0, int)


#: the size bands (the box's longer side, pixels: octaves from 16 to 256) in each of which the
#: Positive stage accepts ``positive_recall`` of the true training proposals, when a band holds at
#: least POSITIVE_BAND_MIN of them
POSITIVE_BANDS = (16.0, 32.0, 64.0, 128.0, 256.0)
POSITIVE_BAND_MIN = 20


def _size_band(x: np.ndarray, max_size: tuple[float, float]) -> np.ndarray:
    """(n,) int: the band of :data:`POSITIVE_BANDS` of each Positive feature row's longer side."""
    return np.digitize(np.maximum(x[:, 2] * max_size[0], x[:, 3] * max_size[1]), POSITIVE_BANDS)


def _recall_by_size(model: TrackerModel, x: np.ndarray, y: np.ndarray, max_size: tuple[float, float]) -> dict:
    """Share of the true training proposals the Positive stage accepts, per size band (longer side)."""
    band = _size_band(x, max_size)
    edges = (0.0, *POSITIVE_BANDS, np.inf)
    ok = model.positive_score(x) > 0
    return {f"{edges[k]:g}-{edges[k + 1]:g} px": round(float(ok[(y == 1) & (band == k)].mean()), 4)
            for k in range(len(edges) - 1) if ((y == 1) & (band == k)).any()}


def _calibrate_positive(w: np.ndarray, b: float, x: np.ndarray, y: np.ndarray, recall: float,
                        max_size: tuple[float, float] | None = None) -> tuple[np.ndarray, float, dict]:
    """Shift the Positive SVM's decision for each orientation so that it accepts ``recall`` of that
    orientation's true proposals in every size band (never raising the SVM's own threshold).

    The SVM's last weight multiplies the orientation label (0 invariant, 1 variant), so the two
    thresholds are ``b`` and ``b + w[5]``. Fitted alone the SVM learns that most variant proposals
    are false and sets the variant threshold above every score: no strip would ever start a track.
    Whether a track is a cylinder is decided again in 3D (the fit), so the Positive stage is tuned
    for recall here, per orientation, and per size: the SVM's weights on width and height are
    negative (most big proposals are false: windows over several objects), and one threshold for
    all sizes turned a third of the true proposals over 256 px away (vessels, tanks), so those
    never started a track. With ``max_size`` (the features' size scale) the shift is the largest
    that any band of :data:`POSITIVE_BANDS` needs.
    """
    w = np.asarray(w, dtype=np.float64).copy()
    score = x @ w + b
    variant = x[:, 5] > 0.5
    shifts = {}
    band = np.zeros(len(x), np.int64) if max_size is None else _size_band(x, max_size)
    for name, m in (("invariant", ~variant), ("variant", variant)):
        shifts[name] = 0.0
        pos_all = score[m & (y == 1)]
        for k in np.unique(band[m & (y == 1)]):
            pos = score[m & (y == 1) & (band == k)]
            if len(pos) < POSITIVE_BAND_MIN and len(pos) < len(pos_all):
                continue                      # too few to set a quantile on (unless it is all there is)
            # the shift that puts the (1 - recall) quantile of the true proposals' scores just above 0
            need = -float(np.quantile(pos, 1 - recall)) + 1e-6
            shifts[name] = max(shifts[name], need)
    b2 = b + shifts["invariant"]
    w[5] = w[5] + shifts["variant"] - shifts["invariant"]
    return w, b2, shifts


def _bootstrap_examples(seqs, truths, tp: TrackerTrainingParams, lk: TemplateTracker, params: TrackerParams,
                        max_score: float, progress):
    """Association pairs from gt tracks: templates from gt boxes, candidates from the proposals."""
    xs, ys = [], []
    keep_back = tp.K + max(tp.bootstrap_gaps) + 2
    tracker = MDPTracker(TrackerModel(np.zeros(6), 0.0, np.zeros(ASSOCIATION_DIM), 0.0, (1.0, 1.0), max_score,
                                      params, lk.params))
    for si, (s, truth) in enumerate(zip(seqs, truths)):
        fr, boxes, scores, variant = _by_frame(s.proposals)
        cache: dict[int, np.ndarray] = {}
        for f in range(1, s.folder.frames + 1):
            cache[f] = lk.prepare(s.folder.read_image(f))
            for old in [k for k in cache if k < f - keep_back]:
                del cache[old]
            sel = np.flatnonzero(fr == f)
            if not len(sel):
                continue
            for tid, track in truth.by_track.items():
                if f not in track or (f % tp.bootstrap_every):
                    continue
                right = iou_matrix(track[f][None], boxes[sel])[0]
                for g in tp.bootstrap_gaps:
                    last = f - g
                    past = [k for k in range(last - params.association_templates + 1, last + 1) if k in track]
                    if last not in track or not past or any(k not in cache for k in past):
                        continue
                    # an Offline ingredient at its last Online frame, as the tracker would hold it
                    t = _Target(0, past[0], track[past[0]], 1.0, truth.variant[tid], tp.K)
                    for k in past[1:]:
                        t.add(k, track[k], 1.0)
                    cand = tracker._gate(t, f, boxes[sel])
                    if not len(cand):
                        continue
                    feats = association_features(lk, [(cache[k], tuple(track[k])) for k in past], cache[f],
                                                 boxes[sel][cand], scores[sel][cand], variant[sel][cand],
                                                 last_box=track[last], predicted_centre=t.predicted_centre(f),
                                                 variant=truth.variant[tid], max_score=max_score)
                    y = np.where(right[cand] >= tp.positive_iou, 1, np.where(right[cand] < tp.negative_iou, -1, 0))
                    xs.append(feats[y != 0])
                    ys.append(y[y != 0])
            if progress:
                progress(f"bootstrap {si + 1}/{len(seqs)}", f, s.folder.frames)
    x = np.concatenate(xs) if xs else np.zeros((0, ASSOCIATION_DIM))
    y = np.concatenate(ys) if ys else np.zeros(0, int)
    return x, y


def _mistakes(model: TrackerModel, s: TrainingSequence, truth: _Truth, tp: TrackerTrainingParams, progress):
    """Run the MDP with its current policy; the wrong and the missed associations as examples."""
    fr, boxes, _, _ = _by_frame(s.proposals)
    xs, ys = [], []
    stats = {"events": 0, "wrong": 0, "missed": 0, "right": 0}

    def observe(ev: AssociationEvent) -> None:
        stats["events"] += 1
        ids, gb, _ = truth.in_frame(ev.last_frame)
        if not len(gb):
            return
        ov = iou_matrix(ev.last_box[None], gb)[0]
        if ov.max() < tp.positive_iou:
            return                                   # the ingredient is on no gt track: nothing to learn
        tid = int(ids[int(np.argmax(ov))])
        target = truth.by_track[tid].get(ev.frame)
        fsel = np.flatnonzero(fr == ev.frame)        # frame-local proposal order = the tracker's
        cand_boxes = boxes[fsel][ev.candidates]
        right = (iou_matrix(target[None], cand_boxes)[0] >= tp.positive_iou) if target is not None \
            else np.zeros(len(ev.candidates), bool)
        chosen = None if ev.chosen is None else int(np.flatnonzero(ev.candidates == ev.chosen)[0])
        if chosen is not None and not right[chosen]:
            xs.append(ev.features[chosen])
            ys.append(-1)
            stats["wrong"] += 1
        elif chosen is None and right.any():
            xs.append(ev.features[int(np.argmax(right))])
            ys.append(1)
            stats["missed"] += 1
        elif chosen is not None:
            stats["right"] += 1

    MDPTracker(model).track(s.folder.read_image, s.folder.frames, s.proposals, observer=observe,
                            progress=progress)
    x = np.array(xs).reshape(-1, ASSOCIATION_DIM)
    return x, np.array(ys, int), stats


def train_tracker(seqs: list[TrainingSequence], *, params: TrackerTrainingParams | None = None,
                  lk: LKParams | None = None,
                  progress: Callable[[str, int, int], None] | None = None,
                  metrics: Callable[[str, dict], None] | None = None) -> tuple[TrackerModel, dict]:
    """Fit the tracker's SVMs and thresholds on labelled sequences with proposals.

    Parameters
    ----------
    seqs : list of TrainingSequence
    params : TrackerTrainingParams, optional
    lk : LKParams, optional
    progress : callable, optional
        ``progress(stage, done, total)``.
    metrics : callable, optional
        ``metrics("pass", figures)`` after each pass of the mistake-driven loop, with ``pass``,
        ``wrong``, ``missed``, ``right`` and ``events`` (associations decided), for live plots.

    Returns
    -------
    model : TrackerModel
    report : dict
        Provenance: the thresholds and how they were set, example counts, mistakes per pass, time.
    """
    tp = params or TrackerTrainingParams()
    lk_tracker = TemplateTracker(params=lk or LKParams())
    if not seqs:
        raise ParameterError("no training sequences")
    t0 = time.perf_counter()
    truths = [_Truth(s.folder) for s in seqs]
    all_gt = np.concatenate([t.boxes for t in truths])
    if not len(all_gt):
        raise SequenceError(f"{seqs[0].folder.path}: the training sequences have no gt boxes")
    max_size = (float(all_gt[:, 2].max()), float(all_gt[:, 3].max()))
    scores = np.concatenate([np.asarray(s.proposals.scores) for s in seqs])
    if not len(scores):
        raise SequenceError("the training sequences have no proposals (run the detector first)")
    max_score = float(max(np.abs(scores).max(), 1e-6))
    thresholds, how = _thresholds(seqs, truths, tp, lk_tracker, progress)
    tparams = TrackerParams(e0=thresholds["e0"], e1=thresholds["e1"], e2=thresholds["e2"], T=thresholds["T"],
                            K=tp.K)
    xp, yp = _positive_examples(seqs, truths, tp, max_size, max_score)
    pw, pb = fit_linear_svm(xp, yp, C=tp.C, balanced=True, seed=tp.seed)
    pw, pb, offsets = _calibrate_positive(pw, pb, xp, yp, tp.positive_recall, max_size)
    xo, yo = _bootstrap_examples(seqs, truths, tp, lk_tracker, tparams, max_score, progress)
    ow, ob = fit_linear_svm(xo, yo, C=tp.C, balanced=False, seed=tp.seed)
    model = TrackerModel(pw, pb, ow, ob, max_size, max_score, tparams, lk_tracker.params)
    passes = []
    x_all, y_all = xo, yo
    for k in range(tp.max_pass):
        made = {"wrong": 0, "missed": 0, "right": 0, "events": 0}
        for si, (s, truth) in enumerate(zip(seqs, truths)):
            cb = (lambda st, d, n, si=si, k=k: progress(f"pass {k + 1} seq {si + 1}/{len(seqs)}", d, n)) \
                if progress else None
            x, y, stats = _mistakes(model, s, truth, tp, cb)
            for key in made:
                made[key] += stats[key]
            if len(y):
                x_all, y_all = np.concatenate([x_all, x]), np.concatenate([y_all, y])
                ow, ob = fit_linear_svm(x_all, y_all, C=tp.C, balanced=False, seed=tp.seed)
                model = TrackerModel(pw, pb, ow, ob, max_size, max_score, tparams, lk_tracker.params)
        passes.append(made)
        if metrics:
            metrics("pass", {"pass": k + 1, **made})
        if made["wrong"] + made["missed"] == 0:
            break
    pos_acc = float(np.mean(np.sign(model.positive_score(xp)) == yp))
    off_acc = float(np.mean(np.where(model.offline_score(x_all) >= 0, 1, -1) == y_all))
    report = {
        "thresholds": thresholds, "how": how, "params": asdict(tp),
        "sequences": [str(s.folder.path) for s in seqs],
        "positive_examples": {"positive": int((yp == 1).sum()), "negative": int((yp == -1).sum()),
                              "training_accuracy": round(pos_acc, 4),
                              "threshold_shift": {k: round(v, 4) for k, v in offsets.items()},
                              "recall": {o: round(float(np.mean(model.positive_score(xp[(yp == 1) & m]) > 0)), 4)
                                         for o, m in (("invariant", xp[:, 5] < 0.5), ("variant", xp[:, 5] > 0.5))
                                         if ((yp == 1) & m).any()},
                              "recall_by_size": _recall_by_size(model, xp, yp, max_size)},
        "offline_examples": {"bootstrap": int(len(yo)), "total": int(len(y_all)),
                             "positive": int((y_all == 1).sum()), "training_accuracy": round(off_acc, 4)},
        "passes": passes, "seconds": round(time.perf_counter() - t0, 1), "slicetrack": __version__,
    }
    return model, report


def proposals_for(folder: SequenceFolder, *, detector_model: str | Path | None, reuse: bool,
                  progress=None) -> Proposals:
    """The proposals of a training sequence: its ``det/`` files when ``reuse`` and present, else the
    detector's (written to ``det/``)."""
    from slicetrack.detection.proposals import propose_sequence, sequence_detector

    if reuse and (folder.path / "det" / "proposals.csv").exists():
        return folder.read_proposals()
    detector, _ = sequence_detector(folder, detector_model)
    props, _ = propose_sequence(folder, detector, progress=progress)
    folder.write_det(props)
    return props


def train_tracker_model(output: str | Path, *, sequences: list[str | Path], detector: str | Path | None = None,
                        reuse_proposals: bool = False, params: TrackerTrainingParams | None = None,
                        progress: Callable[[str, int, int], None] | None = None,
                        metrics: Callable[[str, dict], None] | None = None) -> dict:
    """``slicetrack train tracker``: proposals of each sequence by ``detector``, then
    :func:`train_tracker`; writes ``OUTPUT/tracker/`` and a model index naming the detector part
    (copied into ``OUTPUT/detector/`` when the detector is another model).

    Returns
    -------
    dict
        The provenance written into ``tracker/model.json``.
    """
    import shutil

    from slicetrack.detection.detector_files import load_detector
    from slicetrack.detection.model_files import read_index, write_index
    from slicetrack.detection.proposals import default_model_dir
    from slicetrack.detection.tracker_files import save_tracker

    output = Path(output)
    det_model = Path(detector) if detector is not None else default_model_dir()
    load_detector(det_model)                       # a clear error before hours of work
    folders = []
    for s in sequences:
        folder = SequenceFolder(s)
        missing = folder.check_images()
        if missing:
            raise SequenceError(f"{folder.path}: {len(missing)} of {folder.frames} images missing "
                                f"(first: frame {missing[0]})")
        folders.append(folder)
    seqs = [TrainingSequence(f, proposals_for(f, detector_model=det_model, reuse=reuse_proposals,
                                              progress=progress)) for f in folders]
    model, report = train_tracker(seqs, params=params, progress=progress, metrics=metrics)
    report["detector"] = str(det_model)
    output.mkdir(parents=True, exist_ok=True)
    det_index = read_index(det_model) if (det_model / "model.json").exists() else {}
    det_part = det_index.get("parts", {}).get("detector") if det_index.get("kind") == "slicetrack-model" else None
    if output.resolve() != det_model.resolve():
        src = det_model / det_part if det_part else det_model
        if (output / "detector").exists():
            shutil.rmtree(output / "detector")
        shutil.copytree(src, output / "detector")
    save_tracker(output / "tracker", model, provenance=report)
    pos = report["positive_examples"]
    write_index(output, {"detector": "detector", "tracker": "tracker"},
                provenance={"tracker": f"trained on {len(seqs)} sequences, Positive SVM accuracy "
                                       f"{pos['training_accuracy']}"})
    return report
