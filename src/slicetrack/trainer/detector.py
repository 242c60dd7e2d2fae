"""Training the ingredient detector: ``slicetrack train detector``.

1. Examples: synthetic patches (each patch its own window) and labelled sequences (counting gt
   boxes as positives, windows far from every gt box as negatives). Every fifth frame of each
   sequence is held back for calibration and validation.
2. Fit the part-based stage (latent SVM), the fern ensemble and the orientation classifier.
3. Hard-negative mining over whole training slices: the windows the cascade accepts that match no
   gt box become negatives, and the stages are fitted again.
4. Calibrate the stage thresholds on the held-back slices so each stage keeps the held-back
   ingredients a window can find, and measure recall and false proposals per frame.
5. Ours: the strip stage (:mod:`slicetrack.trainer.strips`), fitted on the same training slices
   and given its own threshold on the held-back ones.
6. Ours: the ring stage (:mod:`slicetrack.detection.rings`), geometry only: nothing to fit, its
   parameters are stored with the model.
7. Write ``MODEL/detector/`` with parameters, arrays, provenance and the validation figures.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from slicetrack import __version__
from slicetrack.datasets.hashing import file_hash
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.detection.cascade import CascadeDetector, Thresholds, orientation_features
from slicetrack.detection.detector_files import save_detector
from slicetrack.detection.ferns import FernEnsemble
from slicetrack.detection.parts import PartLayout, PartModel
from slicetrack.detection.rings import RingParams, RingStage
from slicetrack.detection.score_maps import band_edges
from slicetrack.detection.strips import StripParams
from slicetrack.detection.trees import BoostedTrees
from slicetrack.detection.windows import FAITHFUL_WINDOWS, WindowParams
from slicetrack.errors import ModelError, ParameterError
from slicetrack.evaluation.proposals import FrameTruth, ProposalEvaluation, evaluate, match_frame
from slicetrack.geometry.boxes import iou_matrix
from slicetrack.slicing.mapping import SliceMapping
from slicetrack.trainer.band_thresholds import calibrate_bands
from slicetrack.trainer.strips import fit_strip_stage
from slicetrack.trainer.examples import Examples, frame_examples, frame_truth, patch_examples, read_patch_meta, \
    window_crop_features

__all__ = ["DetectorTrainingParams", "faithful", "train_detector", "train_strips", "validate", "calibrate_final",
           "held_evaluation"]


@dataclass(frozen=True)
class DetectorTrainingParams:
    """How the detector is trained.

    Parameters
    ----------
    seed : int
    negatives_per_frame : int
        Random far-away windows per training slice.
    mining_rounds : int
        Rounds of hard-negative mining.
    mined_per_frame : int
        Most false windows added per slice and round (the highest-scoring).
    stage_recall : (float, float, float)
        Share of held-back ingredients each stage (root, parts, ferns) must keep when calibrated.
    max_false_per_frame : float
        The fern threshold is the lowest that leaves at most this many false proposals per held-back
        frame (below the target of 2 for a margin on unseen scenes).
    C : float
        Regularisation of the part-based SVM.
    held_out_every : int
        Every n-th frame of a sequence is held back.
    verifier : bool
        Fit our verifier stage after the ferns (False: the faithful cascade, scored by the ferns).
    profiles : bool
        Give the verifier the occupancy profiles along and across the window too (on cached windows
        of medium plants +3 points of recall at 2 false proposals per frame; not yet in the shipped
        model, whose full training with them has not been compared on its own).
    verifier_trees, verifier_negatives : int
        Boosting rounds of the verifier; most negative windows it takes from one training slice.
    extend_arcs : bool
        Grow proposals on circle arcs to the whole ring after NMS (ours; see
        :class:`~slicetrack.detection.cascade.CascadeDetector`).
    strips : bool
        Fit the strip stage after the cascade (ours; off in the faithful version).
    rings : bool
        Give the model the ring stage, with default :class:`~slicetrack.detection.rings.RingParams`
        (ours; off in the faithful version).
    strip_trees : int
        Boosting rounds of the strip classifier.
    strip_false_per_frame : float
        False proposals per held-back frame the strips may add to the cascade's.
    strip_frame_step : int
        The strip stage learns from every n-th frame of every training and verifier sequence (not
        only the verifier's frames: a strip crosses one or two slices, and candidates are cheap),
        leaving out the held-back frames.
    strip_context : bool
        Fit the strips' context trees (stacking on the candidates' relations) too.
    strip_flanges : bool
        Cut strip candidates at flange collars too
        (:attr:`~slicetrack.detection.strips.StripParams.split_at_flanges`; not yet in the shipped
        model).
    strip_bends : bool
        Propose strip candidates without their bent ends too
        (:attr:`~slicetrack.detection.strips.StripParams.split_at_bends`).
    verifier_bands : tuple of float
        Edges (px, the window's longest side) of the size bands that each get their own verifier
        threshold, calibrated together for the most held-back hits at ``max_false_per_frame``
        (:func:`~slicetrack.trainer.band_thresholds.calibrate_bands`); empty: one threshold.
    contained : float
        The model's :attr:`~slicetrack.detection.cascade.Thresholds.contained`: a proposal with this
        share of its box inside a larger, better one is dropped after the last NMS (0: off; the
        faithful version has it off). Set before the final thresholds are calibrated, which see it.
    n_ferns, n_comparisons : int
        Base classifiers E and pixel comparisons Q of the ensemble (TLD: 10 and 13, for a tracker
        that learns online from thousands of patches; a detector trained once on ~10^4 windows fills
        2^13-code tables too sparsely, see the note in the README).
    """

    seed: int = 0
    negatives_per_frame: int = 40
    mining_rounds: int = 1
    mined_per_frame: int = 30
    stage_recall: tuple[float, float, float] = (0.995, 0.99, 0.985)
    max_false_per_frame: float = 1.6
    C: float = 0.05
    held_out_every: int = 5
    n_ferns: int = 10
    n_comparisons: int = 13
    verifier: bool = True
    profiles: bool = False
    verifier_trees: int = 200
    verifier_negatives: int = 400
    extend_arcs: bool = True
    strips: bool = True
    rings: bool = True
    strip_trees: int = 200
    strip_false_per_frame: float = 1.2
    strip_frame_step: int = 1
    strip_context: bool = True
    strip_flanges: bool = False
    strip_bends: bool = False
    verifier_bands: tuple[float, ...] = (10.0, 30.0, 100.0)
    contained: float = 0.8

    def __post_init__(self) -> None:
        if not 0 <= self.contained <= 1:
            raise ParameterError(f"contained is a share of a box in [0, 1] (0: off), not {self.contained}")
        if self.negatives_per_frame < 1 or self.mining_rounds < 0 or self.held_out_every < 2:
            raise ParameterError("negatives-per-frame >= 1, mining rounds >= 0, held-out-every >= 2")
        if not all(0 < r <= 1 for r in self.stage_recall):
            raise ParameterError("stage recalls must be within (0, 1]")
        if self.strip_frame_step < 1:
            raise ParameterError("the strip frame step must be at least 1")
        object.__setattr__(self, "verifier_bands", band_edges(self.verifier_bands))


def faithful(params: DetectorTrainingParams) -> tuple[DetectorTrainingParams, WindowParams]:
    """The paper's cascade as it is, for the side-by-side comparison: ``params`` without our verifier,
    growing arcs, strips and rings, and the 7.1 windows (square, >= 40 px, exhaustive)."""
    return (replace(params, verifier=False, extend_arcs=False, strips=False, rings=False, contained=0.0),
            FAITHFUL_WINDOWS)


def _fit(ex: Examples, layout: PartLayout, params: DetectorTrainingParams,
         windows: WindowParams) -> CascadeDetector:
    from sklearn.linear_model import LogisticRegression

    parts = PartModel(layout=layout, C=params.C, random_state=params.seed).fit(ex.root, ex.fine, ex.label)
    ferns = FernEnsemble(n_ferns=params.n_ferns, n_comparisons=params.n_comparisons,
                         random_state=params.seed).fit(ex.fern, ex.label)
    pos = ex.label == 1
    feats = orientation_features(ex.root[pos], ex.windows[pos])
    y = ex.variant[pos]
    if len(set(y.tolist())) == 2:
        lr = LogisticRegression(C=1.0, max_iter=2000, class_weight="balanced").fit(feats, y)
        orient = np.r_[lr.coef_[0], lr.intercept_[0]]
    else:   # one class only: a constant answer
        orient = np.r_[np.zeros(feats.shape[1]), 20.0 if (y == 1).all() else -20.0]
    # provisional thresholds until calibration: the root filter keeps 98 % of the training positives;
    # the occupancy range is the training ingredients' (widened a little), and it stays
    root_t = float(np.quantile(parts.root_scores(ex.root[pos]), 0.02))
    parts_t = float(np.quantile(parts.decision_function(ex.root[pos], ex.fine[pos]), 0.02))
    occ = ex.occupancy[pos]
    occ_min, occ_max = float(np.quantile(occ, 0.005)) * 0.8, min(1.0, float(np.quantile(occ, 0.995)) * 1.25)
    return CascadeDetector(parts, ferns, orient, windows=windows, profiles=params.profiles,
                           extend=params.extend_arcs,
                           thresholds=Thresholds(occupancy_min=occ_min, occupancy_max=occ_max, root=root_t,
                                                 parts=parts_t, ferns=0.5,
                                                 # ours: the faithful exhaustive scan has no edge-support test
                                                 edge_support=1.0 if windows.mode == "regions" else 0.0))


def _frames(folders: list[SequenceFolder], every: int, steps: list[int]):
    """(folder, frame, truth, held_out) of every ``step``-th frame with gt of each sequence."""
    for folder, step in zip(folders, steps):
        truth = frame_truth(folder)
        for k, f in enumerate(sorted(truth)[::step]):
            yield folder, f, truth[f], (k % every) == every - 1


def _sequence_arg(s) -> tuple[str, int]:
    """A sequence given as a path, or as ``PATH:N`` (every N-th frame), or as a (path, N) pair."""
    if isinstance(s, tuple):
        return str(s[0]), int(s[1])
    text = str(s)
    head, sep, tail = text.rpartition(":")
    if sep and tail.isdigit() and head:
        if int(tail) < 1:
            raise ParameterError(f"{text}: the frame step must be at least 1")
        return head, int(tail)
    return text, 1


def _mine(detector: CascadeDetector, image: np.ndarray, truth, limit: int) -> np.ndarray:
    """The accepted windows of a slice that overlap no gt box (the hard negatives), best first."""
    det = detector.detect(image, ferns_floor=0.0)     # the best-scoring false windows, threshold or not
    boxes = det.boxes
    if not len(boxes):
        return np.zeros((0, 4))
    if len(truth[0]):
        false = iou_matrix(boxes, truth[0]).max(axis=1) < 0.5     # false proposals by the evaluation's rule
        boxes, scores = boxes[false], det.scores[false]
    else:
        scores = det.scores
    return boxes[np.argsort(-scores)][:limit]


def _calibrate(detector: CascadeDetector, held: list, recalls: tuple[float, float, float], *,
               ferns: bool = False) -> Thresholds:
    """Thresholds of the root, part and fern stages that keep the held-back ingredients: for each
    counting gt box the windows overlapping it by IoU >= 0.5; each stage's threshold is the quantile
    of the best score over those windows that leaves the wanted share, of the invariant and of the
    variant ingredients alike (the lower of the two). The fern threshold is set so too when
    ``ferns`` (a verifier follows); the last stage's threshold is set by :func:`calibrate_final` on
    the final proposals."""
    per_gt = []
    for image, truth in held:
        boxes, flags, variant = truth
        pos, var = boxes[flags == 1], variant[flags == 1]
        if not len(pos):
            continue
        s = detector.score_windows(image, keep_all=True, near=pos)
        if not len(s["windows"]):
            continue
        ov = iou_matrix(pos, s["windows"]) >= 0.5
        for g in range(len(pos)):
            idx = np.flatnonzero(ov[g])
            if len(idx):
                per_gt.append((s["root"][idx], s["parts"][idx], s["ferns"][idx], bool(var[g])))
    if not per_gt:
        raise ModelError("no held-back ingredient is covered by any scanning window: nothing to calibrate on")

    def quantile(values: list[tuple[float, bool]], keep: float) -> float:
        qs = [float(np.quantile([v for v, c in values if c == cls], 1 - keep))
              for cls in (False, True) if any(c == cls for _, c in values)]
        return min(qs)

    t_root = quantile([(r.max(), v) for r, _, _, v in per_gt], recalls[0])
    kept = [(r, p, f, v) for r, p, f, v in per_gt if (r >= t_root).any()]
    t_parts = quantile([(p[r >= t_root].max(), v) for r, p, f, v in kept], recalls[1])
    if not ferns:
        return replace(detector.thresholds, root=t_root, parts=t_parts, ferns=0.0)
    kept2 = [(r, p, f, v) for r, p, f, v in kept if ((r >= t_root) & (p >= t_parts)).any()]
    t_ferns = quantile([(f[(r >= t_root) & (p >= t_parts)].max(), v) for r, p, f, v in kept2], recalls[2])
    return replace(detector.thresholds, root=t_root, parts=t_parts, ferns=t_ferns)


def _verifier_examples(detector: CascadeDetector, image: np.ndarray, truth, rng: np.random.Generator,
                       max_negatives: int) -> tuple[np.ndarray, np.ndarray]:
    """Feature rows and labels of the windows of a training slice that reach the verifier: 1 when a
    window overlaps a counting gt box by IoU >= 0.6, 0 when it overlaps every gt box by < 0.4."""
    s = detector.score_windows(image, features=True)
    w = s["windows"][s["reached"]]
    X = s["features"]
    if not len(w):
        return X, np.zeros(0, int)
    boxes, flags, _ = truth
    if len(boxes):
        ov = iou_matrix(w, boxes)
        best_count = ov[:, flags == 1].max(axis=1) if (flags == 1).any() else np.zeros(len(w))
        best_any = ov.max(axis=1)
    else:
        best_count = best_any = np.zeros(len(w))
    pos = best_count >= 0.6
    neg = np.flatnonzero(best_any < 0.4)
    if len(neg) > max_negatives:
        neg = np.sort(rng.choice(neg, max_negatives, replace=False))
    idx = np.r_[np.flatnonzero(pos), neg]
    return X[idx], np.r_[np.ones(int(pos.sum()), int), np.zeros(len(neg), int)]


def held_evaluation(detector: CascadeDetector, held: list, *, floor: float | None = 0.0
                    ) -> tuple[ProposalEvaluation, dict]:
    """Proposals on the held-back slices down to the fern score ``floor``, matched to their gt, and
    the windows entering each stage summed over the slices."""
    matches, stages = [], {}
    for image, (boxes, flags, variant) in held:
        det = detector.detect(image() if callable(image) else image, ferns_floor=floor)
        for k, v in det.stages.items():
            stages[k] = stages.get(k, 0) + v
        truth = FrameTruth(boxes, flags, variant)
        matches.append((truth, match_frame(truth, det.boxes, det.scores)))
    return evaluate(matches), stages


def validate(detector: CascadeDetector, held: list) -> dict:
    """Recall of counting gt boxes at IoU >= 0.5 (all, invariant, variant), false proposals per
    frame and the stage counts, at the detector's thresholds."""
    ev, stages = held_evaluation(detector, held, floor=None)
    return {**ev.at(detector.final_threshold), "stages": stages}


def calibrate_final(detector: CascadeDetector, held: list, max_false_per_frame: float) -> tuple[float, dict]:
    """The threshold of the last stage (the verifier's, or the ferns' without one) with at most
    ``max_false_per_frame`` false proposals per held-back frame, and the figures there (with a
    thinned precision-recall curve)."""
    ev, stages = held_evaluation(detector, held, floor=0.0)
    t = max(0.0, ev.threshold_for(max_false_per_frame))
    return t, _figures(ev, t, stages)


def _figures(ev, t: float, stages: dict) -> dict:
    """Held-back figures at threshold ``t`` with a thinned precision-recall curve."""
    figures = {**ev.at(t), "stages": stages}
    c = ev.curve()
    if len(c["threshold"]):
        pick = np.unique(np.linspace(0, len(c["threshold"]) - 1, 60).round().astype(int))
        figures["curve"] = {k: [round(float(x), 4) for x in v[pick]] for k, v in c.items()}
    return figures


def validate_curve(detector: CascadeDetector, held: list) -> dict:
    """The figures of :func:`calibrate_final` at the detector's own final threshold."""
    ev, stages = held_evaluation(detector, held, floor=0.0)
    return _figures(ev, detector.final_threshold, stages)


def _strip_frames(folders: list[SequenceFolder], frames: list, step: int) -> list:
    """(folder, frame, truth) the strip stage learns from: every ``step``-th frame with gt of each
    sequence but the held-back ones of ``frames`` (as :func:`_frames` gives them). Their neighbours
    stay, as they do for every other stage (they are most of a sequence at its default step)."""
    held = {(fo.path, f) for fo, f, _, h in frames if h}
    out = []
    for folder in folders:
        truth = frame_truth(folder)
        out.extend((folder, f, truth[f]) for f in sorted(truth)[::step] if (folder.path, f) not in held)
    return out


def _strip_stage(detector: CascadeDetector, frames: list, held: list, params: DetectorTrainingParams, *,
                 pixel: float, progress) -> tuple[CascadeDetector, dict]:
    """The strip stage fitted on training frames ``(folder, frame, truth)`` (read one at a time)."""
    train = [(lambda fo=fo, f=f: fo.read_image(f), tr, str(fo.path)) for fo, f, tr in frames]
    return fit_strip_stage(detector, train, held, pixel=pixel,
                           params=StripParams(split_at_flanges=params.strip_flanges,
                                              split_at_bends=params.strip_bends),
                           trees=params.strip_trees, seed=params.seed,
                           max_added_false=params.strip_false_per_frame, context=params.strip_context,
                           progress=progress)


def _summary(figures: dict) -> str:
    """One line of the validation figures (with the strips' when the model has them)."""
    if not figures:
        return ""
    f = (figures.get("strips") or {}).get("held_out") or figures
    return f"recall {f.get('recall')} (variant {f.get('recall_variant')}) at {f.get('false_per_frame')} false/frame"


def train_detector(
    out: str | Path,
    *,
    patches: list[str | Path] = (),
    sequences: list[str | Path] = (),
    verifier_sequences: list[str | Path] = (),
    params: DetectorTrainingParams | None = None,
    windows: WindowParams | None = None,
    layout: PartLayout | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    metrics: Callable[[str, dict], None] | None = None,
) -> dict:
    """Train the cascade and write ``out/detector/``.

    Parameters
    ----------
    out : str or Path
        Model directory.
    patches : list of patch folders
    sequences : list of sequence folders with gt
        Each a path, or ``PATH:N`` to take every N-th frame only.
    verifier_sequences : list of sequence folders with gt
        More scenes for the last stage only (same forms): their training frames give verifier
        examples, their held-back frames join the calibration and validation. The verifier learns
        what tells an ingredient from everything else in a plant, and that generalises to unseen
        plants only with many plants (on medium plants, 10 training scenes instead of 2 lift the
        unseen plant's recall at 2 false proposals per frame from 0.67 to 0.77); the earlier
        stages need no more than a few.
    params : DetectorTrainingParams
    windows : WindowParams, optional
        By default set from the sequences' pixel size (a 0.03 m radius pipe must be found).
    layout : PartLayout
    progress : callable, optional
    metrics : callable, optional
        ``metrics(name, figures)`` as figures become known while training runs (for live plots):
        ``"validation before mining"`` (recall and false proposals per held-back frame of the first
        fit) and, after each round of hard-negative mining, ``"mining"`` with ``round``, ``mined`` and
        ``mined_per_frame`` (the false windows the current cascade still passes on training frames).

    Returns
    -------
    dict
        The provenance written into the model (with the validation figures).
    """
    params = params or DetectorTrainingParams()
    layout = layout or PartLayout()
    t0 = time.perf_counter()
    rng = np.random.default_rng(params.seed)
    seq_args = [_sequence_arg(s) for s in sequences]
    folders = [SequenceFolder(p) for p, _ in seq_args]
    ver_args = [_sequence_arg(s) for s in verifier_sequences]
    ver_folders = [SequenceFolder(p) for p, _ in ver_args]
    if not folders and not patches:
        raise ParameterError("give patch folders, sequences or both")
    if ver_folders and not (params.verifier and folders):
        raise ParameterError("verifier sequences need the verifier stage and training sequences")
    pixels, renders = set(), []
    for folder in folders + ver_folders:
        m = SliceMapping.from_json(folder.slices_json(), where=str(folder.path / "slices.json"))
        pixels.add(round(m.pixel, 9))
        renders.append(m.render.to_json())
    for pdir in patches:
        meta = read_patch_meta(pdir)["params"]
        pixels.add(round(meta["pixel"], 9))
        renders.append(meta["render"])
    if len(pixels) != 1:
        raise ModelError(f"training data rendered at different pixel sizes {sorted(pixels)}")
    keys = ("mode", "saturate", "floor_level")
    if any(tuple(r.get(k) for k in keys) != tuple(renders[0].get(k) for k in keys) for r in renders):
        raise ModelError("training data rendered with different grey mappings")
    pixel = pixels.pop()
    windows = windows or WindowParams.for_pixel(pixel)

    parts: list[Examples] = []
    for k, pdir in enumerate(patches):
        parts.append(patch_examples(pdir, layout, context=windows.context))
        if progress:
            progress("patches", k + 1, len(patches))
    frames = list(_frames(folders, params.held_out_every, [n for _, n in seq_args]))
    train_frames = [(fo, f, tr) for fo, f, tr, held in frames if not held]
    held_frames = [(fo, f, tr) for fo, f, tr, held in frames if held]
    for k, (folder, f, truth) in enumerate(train_frames):
        parts.append(frame_examples(folder.read_image(f), truth, layout, windows, rng,
                                    negatives=params.negatives_per_frame))
        if progress:
            progress("examples", k + 1, len(train_frames))
    ex = Examples.join(parts)
    counts = {"positives": int(ex.label.sum()), "negatives": int((ex.label == 0).sum())}
    detector = _fit(ex, layout, params, windows)
    held = [(folder.read_image(f), truth) for folder, f, truth in held_frames]
    ver_frames = list(_frames(ver_folders, params.held_out_every, [n for _, n in ver_args]))
    ver_train = [(fo, f, tr) for fo, f, tr, h in ver_frames if not h]
    held_all = held + [(fo.read_image(f), tr) for fo, f, tr, h in ver_frames if h]
    before = calibrate_final(detector, held, params.max_false_per_frame)[1] if held else {}
    before.pop("curve", None)
    if metrics and before:
        metrics("validation before mining", dict(before))
    mined_total = 0
    for round_ in range(params.mining_rounds):
        mined = []
        for k, (folder, f, truth) in enumerate(train_frames):
            img = folder.read_image(f)
            hard = _mine(detector, img, truth, params.mined_per_frame)
            if len(hard):
                r, fi, fe, oc = window_crop_features(img, hard, layout, context=windows.context)
                mined.append(Examples(r, fi, fe, hard, np.zeros(len(hard), int), np.zeros(len(hard), int), oc))
            if progress:
                progress(f"mining {round_ + 1}", k + 1, len(train_frames))
        if not mined:
            break
        add = Examples.join(mined)
        mined_total += len(add)
        if metrics:
            metrics("mining", {"round": round_ + 1, "mined": len(add),
                               "mined_per_frame": len(add) / max(len(train_frames), 1)})
        ex = Examples.join([ex, add])
        detector = _fit(ex, layout, params, windows)
    if held:
        if progress:
            progress("calibrating", 0, 1)
        detector.thresholds = replace(_calibrate(detector, held, params.stage_recall, ferns=params.verifier),
                                      contained=params.contained)
        if progress:
            progress("calibrating", 1, 1)
        if params.verifier:
            Xs, ys = [], []
            for k, (folder, f, truth) in enumerate(train_frames + ver_train):
                X, y = _verifier_examples(detector, folder.read_image(f), truth, rng, params.verifier_negatives)
                Xs.append(X)
                ys.append(y)
                if progress:
                    progress("verifier", k + 1, len(train_frames) + len(ver_train))
            X, y = np.concatenate(Xs), np.concatenate(ys)
            counts["verifier_positives"], counts["verifier_negatives"] = int(y.sum()), int((y == 0).sum())
            detector.verifier = BoostedTrees(max_iter=params.verifier_trees, random_state=params.seed).fit(X, y)
        bands = {}
        if params.verifier and params.verifier_bands:
            if progress:
                progress("calibrating bands", 0, 1)
            detector.thresholds, bands = calibrate_bands(detector, held_all, params.max_false_per_frame,
                                                         params.verifier_bands)
            t_final, figures = detector.thresholds.verifier, validate_curve(detector, held_all)
        else:
            t_final, figures = calibrate_final(detector, held_all, params.max_false_per_frame)
        detector.thresholds = replace(detector.thresholds, **{"verifier" if params.verifier else "ferns": t_final})
        if bands:
            figures["bands"] = bands
        if params.strips:
            strip_train = _strip_frames(folders + ver_folders, frames + ver_frames, params.strip_frame_step)
            detector, figures["strips"] = _strip_stage(detector, strip_train, held_all, params,
                                                       pixel=pixel, progress=progress)
    else:
        figures = {}
    if params.rings:
        detector = detector.with_rings(RingStage(RingParams(), pixel=pixel))
    provenance = {
        "slicetrack": __version__, "seed": params.seed, "trained_seconds": round(time.perf_counter() - t0, 1),
        "training": asdict(params), "patches": [str(Path(p).resolve()) for p in patches],
        "sequences": [{"path": str(f.path.resolve()), "frame_step": n, "slices": file_hash(f.path / "slices.json")}
                      for f, (_, n) in zip(folders, seq_args)],
        "verifier_sequences": [{"path": str(f.path.resolve()), "frame_step": n,
                                "slices": file_hash(f.path / "slices.json")} for f, (_, n) in zip(ver_folders, ver_args)],
        "examples": counts, "mined_negatives": mined_total, "held_out_frames": len(held_all),
        "validation_before_mining": before, "validation": figures,
        "thresholds": asdict(detector.thresholds),
        "summary": _summary(figures),
    }
    render = renders[0]
    save_detector(out, detector, pixel=pixel, render=render, provenance=provenance)
    return provenance


def train_strips(
    model: str | Path,
    *,
    sequences: list[str | Path],
    verifier_sequences: list[str | Path] = (),
    params: DetectorTrainingParams | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict:
    """Fit the strip stage of a trained model's cascade and write the model back (its cascade kept;
    with ``params.verifier_bands`` its verifier's band thresholds calibrated again first, as
    :func:`train_detector` does before the strips).

    The training and held-back frames are those :func:`train_detector` takes from the same
    sequences with the same ``params``, so a model trained with the strip stage and one given it
    here afterwards are the same.

    Returns
    -------
    dict
        The model's provenance, with the strip figures under ``validation.strips``.
    """
    from slicetrack.detection.detector_files import load_detector

    params = params or DetectorTrainingParams()
    detector, doc = load_detector(model)
    if detector.verifier is None:
        raise ParameterError(f"{model}: the strip stage joins a cascade with our verifier, not the faithful one")
    t0 = time.perf_counter()
    seq_args = [_sequence_arg(s) for s in sequences]
    ver_args = [_sequence_arg(s) for s in verifier_sequences]
    folders = [SequenceFolder(p) for p, _ in seq_args]
    ver_folders = [SequenceFolder(p) for p, _ in ver_args]
    if not folders:
        raise ParameterError("give the training sequences the model was trained on")
    frames = list(_frames(folders, params.held_out_every, [n for _, n in seq_args]))
    ver_frames = list(_frames(ver_folders, params.held_out_every, [n for _, n in ver_args]))
    train = _strip_frames(folders + ver_folders, frames + ver_frames, params.strip_frame_step)
    # the held-back order of train_detector (the training sequences' first, then the verifier's),
    # each image read when it is needed
    held = [(lambda fo=fo, f=f: fo.read_image(f), tr) for fo, f, tr, h in frames + ver_frames if h]
    p = doc["params"]
    prov = dict(doc.get("provenance", {}))
    validation = dict(prov.get("validation", {}))
    detector = detector.with_thresholds(replace(detector.thresholds, contained=params.contained))
    if params.verifier_bands:
        # the verifier's band thresholds first, as train_detector sets them before the strips
        if progress:
            progress("calibrating bands", 0, 1)
        cascade = detector.with_strips(None).with_rings(None)
        thresholds, bands = calibrate_bands(cascade, held, params.max_false_per_frame, params.verifier_bands)
        detector = detector.with_thresholds(thresholds)
        validation = {**validate_curve(cascade.with_thresholds(thresholds), held), "bands": bands}
    detector, figures = _strip_stage(detector, train, held, params, pixel=float(p["pixel"]), progress=progress)
    prov["validation"] = {**validation, "strips": figures}
    prov["training"] = {**prov.get("training", {}), **{k: getattr(params, k) for k in
                                                        ("strips", "strip_trees", "strip_false_per_frame",
                                                         "strip_frame_step", "strip_context", "strip_flanges",
                                                         "strip_bends", "verifier_bands", "max_false_per_frame",
                                                         "contained")}}
    prov["thresholds"] = asdict(detector.thresholds)
    prov["strips_seconds"] = round(time.perf_counter() - t0, 1)
    prov["summary"] = _summary(prov["validation"])
    save_detector(model, detector, pixel=float(p["pixel"]), render=p["render"], provenance=prov)
    return prov
