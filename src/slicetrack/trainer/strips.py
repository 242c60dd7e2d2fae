"""Training the strip stage of the detector (:mod:`slicetrack.detection.strips`).

Examples are the strip candidates of the training slices: 1 when a candidate overlaps a counting
*variant* gt box by IoU >= 0.5 (the stage is there for strips; rings are the windows' job), 0 when
it overlaps every gt box by < 0.3, left out in between. The boosted trees are fitted with classes
balanced. The context trees (stacking) learn from the candidates' rows with their relations to the
others (:func:`~slicetrack.detection.strips.strip_relations`) under first probabilities that trees
fitted on the *other* half of the training sequences gave, as unseen scenes will get them; the
threshold is set on the held-back slices so that the strips add at most ``max_added_false`` false
proposals per frame to the cascade's own, after the last NMS.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from slicetrack.detection.cascade import CascadeDetector
from slicetrack.detection.strips import StripParams, StripStage, strip_relations, strip_rows
from slicetrack.detection.trees import BoostedTrees
from slicetrack.detection.windows import occupancy_integral
from slicetrack.evaluation.proposals import FrameTruth, evaluate, match_frame
from slicetrack.geometry.boxes import iou_matrix

__all__ = ["strip_examples", "fit_strip_stage"]


def strip_examples(image: np.ndarray, truth, params: StripParams, *,
                   pixel: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (n, 4), feature rows (n, N_FEATURES) and labels (n,) of one training slice's strip
    candidates: 1 and 0 as the module says, -1 for those in between (left out of the fits, but
    there for the relations of the others).

    ``truth`` is ``(boxes (k, 4), flags (k,), variant (k,))``.
    """
    boxes, X = strip_rows(image, occupancy_integral(image), params, pixel=pixel)
    label = np.full(len(boxes), -1)
    if not len(boxes):
        return boxes, X, label
    gt, flags, variant = truth
    if len(gt):
        ov = iou_matrix(boxes, gt)
        wanted = (np.asarray(flags) == 1) & np.asarray(variant, bool)
        best_var = ov[:, wanted].max(axis=1) if wanted.any() else np.zeros(len(boxes))
        best_any = ov.max(axis=1)
    else:
        best_var = best_any = np.zeros(len(boxes))
    label[best_any < 0.3] = 0
    label[best_var >= 0.5] = 1
    return boxes, X, label


def _fit(frames: list, trees: int, seed: int) -> BoostedTrees | None:
    """Trees on the labelled rows of ``frames`` (boxes, X, labels); None without both classes."""
    X = np.concatenate([x[lab >= 0] for _, x, lab in frames])
    y = np.concatenate([lab[lab >= 0] for _, _, lab in frames])
    if not (y == 1).any() or not (y == 0).any():
        return None
    return BoostedTrees(max_iter=trees, random_state=seed).fit(X, y)


def _context_trees(frames: list, groups: np.ndarray, trees: int, seed: int) -> tuple[BoostedTrees | None, str]:
    """The context trees on out-of-fold first probabilities: the sequences (``groups``, one per
    frame) in two halves, each scored by trees fitted on the other (alternate frames when there is
    one sequence). None and the reason when a half has nothing to learn from."""
    names = np.unique(groups)
    fold = (np.searchsorted(names, groups) % 2) if len(names) > 1 else np.arange(len(frames)) % 2
    first = [np.zeros(len(b)) for b, _, _ in frames]
    for k in (0, 1):
        other = _fit([fr for fr, f in zip(frames, fold) if f != k], trees, seed)
        if other is None:
            return None, "a half of the training sequences holds no strip and background to learn from"
        for i in np.flatnonzero(fold == k):
            if len(frames[i][0]):
                first[i] = other.predict_proba(frames[i][1])
    rows = [(b, np.concatenate([x, strip_relations(b, q)], axis=1), lab) for (b, x, lab), q in zip(frames, first)]
    return _fit(rows, trees, seed), ""


def _contained(detector: CascadeDetector, merged: tuple) -> tuple:
    """The output of ``detector.merge_strips`` without the proposals held in better ones, as the
    detector's :meth:`~slicetrack.detection.cascade.CascadeDetector.decide` drops them (greedy in
    score order, so the cut found on them holds). The cascade's own proposals it merges were
    dropped among themselves already, and, as for the rings left out here, a box whose holder the
    strips' NMS takes away is kept by ``decide`` but not here: the calibration's approximation."""
    if detector.thresholds.contained <= 0:
        return merged
    return detector.drop_contained(*merged[:5])


def fit_strip_stage(detector: CascadeDetector, train: list, held: list, *, pixel: float,
                    params: StripParams | None = None, trees: int = 200, seed: int = 0,
                    max_added_false: float = 1.2, context: bool = True,
                    progress: Callable[[str, int, int], None] | None = None) -> tuple[CascadeDetector, dict]:
    """Fit the strip stage and set its threshold; the detector is returned with it.

    Parameters
    ----------
    detector : CascadeDetector
        The calibrated cascade (its own proposals are what the strips add to; a strip stage it
        already has is replaced).
    train : list of (image, truth, group)
        Training slices: the image (h, w) uint8 or a callable returning it, truth as in
        :func:`strip_examples`, and the name of the sequence it is from (the halves of the
        context trees' folds).
    held : list of (image, truth)
        Held-back slices.
    pixel : float
        The slices' pixel size, m.
    max_added_false : float
        False proposals per held-back frame the strips may add.
    context : bool
        Fit the context trees too.

    Returns
    -------
    detector : CascadeDetector
        A copy holding the stage, its threshold in ``thresholds.strips`` (the detector itself, and
        ``skipped`` in the figures, when the training slices hold no strip to learn from).
    figures : dict
        Examples, the threshold and the held-back figures with the strips.
    """
    params = params or StripParams()
    frames = []
    for k, (image, truth, _) in enumerate(train):
        frames.append(strip_examples(image() if callable(image) else image, truth, params, pixel=pixel))
        if progress:
            progress("strips", k + 1, len(train))
    y = np.concatenate([lab for _, _, lab in frames]) if frames else np.zeros(0, int)
    examples = {"positives": int((y == 1).sum()), "negatives": int((y == 0).sum()), "frames": len(frames)}
    first = _fit(frames, trees, seed) if frames else None
    if first is None:
        # nothing to learn from (no strip among the training slices): the model goes without
        return detector.with_strips(None), {"examples": examples, "skipped": "no variant ingredient and background among the "
                                                            "training slices' strip candidates"}
    ctx, why = None, "not asked for"
    if context:
        if progress:
            progress("strip context", 0, 1)
        ctx, why = _context_trees(frames, np.array([str(g) for _, _, g in train]), trees, seed)
        if progress:
            progress("strip context", 1, 1)
    del frames
    stage = StripStage(params, first, pixel=pixel, context=ctx)
    # the cascade's own proposals are those without any strip stage the model had before (nor its
    # ring stage, which the returned detector keeps)
    detector, out = detector.with_strips(None).with_rings(None), detector.with_strips(stage)
    # the cascade's own proposals of each held-back slice, then the strips merged in at the lowest
    # cut with their probability as score (the strips' threshold at the cascade's makes the map of
    # strip_scores the identity): NMS is greedy in score order, so the strips kept at a higher cut
    # are those scoring above it, and the cut is where the false ones reach the allowance
    final = float(np.clip(detector.final_threshold, 0.0, 1.0))
    out.thresholds = replace(detector.thresholds, strips=final)
    held_props, false_strip = [], []
    for k, (image, truth) in enumerate(held):
        img = image() if callable(image) else image
        det = detector.detect(img)
        held_props.append((det, FrameTruth(*truth)))
        merged = out.merge_strips(img, det.boxes, det.scores, det.part_scores, det.orientation, cut=0.0)
        boxes, scores, part_scores = _contained(out, merged)[:3]
        m = match_frame(held_props[-1][1], boxes, scores)
        false_strip.append(scores[(m.kind == 0) & np.isnan(part_scores)])
        if progress:
            progress("calibrating strips", k + 1, len(held))
    false_strip = np.sort(np.concatenate(false_strip) if false_strip else np.zeros(0))[::-1]
    allowed = int(np.floor(max_added_false * max(len(held), 1)))
    cut = 0.0 if len(false_strip) <= allowed else float(np.nextafter(false_strip[allowed], np.inf))
    out.thresholds = replace(detector.thresholds, strips=min(cut, 1.0))
    matches = []
    for (image, _), (det, t) in zip(held, held_props):
        img = image() if callable(image) else image
        boxes, scores = _contained(out, out.merge_strips(img, det.boxes, det.scores, det.part_scores,
                                                         det.orientation, cut=final))[:2]
        matches.append((t, match_frame(t, boxes, scores)))
    ev = evaluate(matches).at()
    figures = {"examples": examples, "threshold": cut, "max_added_false": max_added_false,
               "context": ctx is not None, **({} if ctx is not None else {"no_context": why}),
               "held_out": {k: ev[k] for k in ("recall", "recall_invariant", "recall_variant",
                                               "false_per_frame", "frames")}}
    return out, figures
