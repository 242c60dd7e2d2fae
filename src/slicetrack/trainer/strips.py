"""Training the strip stage of the detector (:mod:`slicetrack.detection.strips`).

Examples are the strip candidates of the training slices: 1 when a candidate overlaps a counting
*variant* gt box by IoU >= 0.5 (the stage is there for strips; rings are the windows' job), 0 when
it overlaps every gt box by < 0.3, left out in between. The boosted trees are fitted with classes
balanced; the threshold is set on the held-back slices so that the strips add at most
``max_added_false`` false proposals per frame to the cascade's own, after the last NMS.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from slicetrack.detection.cascade import CascadeDetector
from slicetrack.detection.strips import StripParams, StripStage, strip_rows
from slicetrack.detection.trees import BoostedTrees
from slicetrack.detection.windows import occupancy_integral
from slicetrack.evaluation.proposals import FrameTruth, evaluate, match_frame
from slicetrack.geometry.boxes import iou_matrix

__all__ = ["strip_examples", "fit_strip_stage"]


def strip_examples(image: np.ndarray, truth, params: StripParams, *, pixel: float) -> tuple[np.ndarray, np.ndarray]:
    """Feature rows (n, N_FEATURES) and labels (n,) of one training slice's strip candidates.

    ``truth`` is ``(boxes (k, 4), flags (k,), variant (k,))``; candidates between the positive and
    negative overlaps are left out.
    """
    boxes, X = strip_rows(image, occupancy_integral(image), params, pixel=pixel)
    if not len(boxes):
        return X, np.zeros(0, int)
    gt, flags, variant = truth
    if len(gt):
        ov = iou_matrix(boxes, gt)
        wanted = (np.asarray(flags) == 1) & np.asarray(variant, bool)
        best_var = ov[:, wanted].max(axis=1) if wanted.any() else np.zeros(len(boxes))
        best_any = ov.max(axis=1)
    else:
        best_var = best_any = np.zeros(len(boxes))
    pos, neg = best_var >= 0.5, best_any < 0.3
    keep = pos | neg
    return X[keep], pos[keep].astype(int)


def fit_strip_stage(detector: CascadeDetector, train: list, held: list, *, pixel: float,
                    params: StripParams | None = None, trees: int = 200, seed: int = 0,
                    max_added_false: float = 1.2,
                    progress: Callable[[str, int, int], None] | None = None) -> tuple[CascadeDetector, dict]:
    """Fit the strip stage and set its threshold; the detector is returned with it.

    Parameters
    ----------
    detector : CascadeDetector
        The calibrated cascade (its own proposals are what the strips add to; a strip stage it
        already has is replaced).
    train, held : list of (image (h, w) uint8 or a callable returning it, truth)
        Training and held-back slices, truth as in :func:`strip_examples`.
    pixel : float
        The slices' pixel size, m.
    max_added_false : float
        False proposals per held-back frame the strips may add.

    Returns
    -------
    detector : CascadeDetector
        A copy holding the stage, its threshold in ``thresholds.strips`` (the detector itself, and
        ``skipped`` in the figures, when the training slices hold no strip to learn from).
    figures : dict
        Examples, the threshold and the held-back figures with the strips.
    """
    params = params or StripParams()
    Xs, ys = [], []
    for k, (image, truth) in enumerate(train):
        X, y = strip_examples(image() if callable(image) else image, truth, params, pixel=pixel)
        Xs.append(X)
        ys.append(y)
        if progress:
            progress("strips", k + 1, len(train))
    X, y = np.concatenate(Xs), np.concatenate(ys)
    examples = {"positives": int(y.sum()), "negatives": int((y == 0).sum())}
    if not examples["positives"] or not examples["negatives"]:
        # nothing to learn from (no strip among the training slices): the model goes without
        return detector.with_strips(None), {"examples": examples, "skipped": "no variant ingredient and background among the "
                                                            "training slices' strip candidates"}
    stage = StripStage(params, BoostedTrees(max_iter=trees, random_state=seed).fit(X, y), pixel=pixel)
    # the cascade's own proposals are those without any strip stage the model had before
    detector, out = detector.with_strips(None), detector.with_strips(stage)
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
        boxes, scores, part_scores, _, _ = out.merge_strips(img, det.boxes, det.scores, det.part_scores,
                                                            det.orientation, cut=0.0)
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
        boxes, scores = out.merge_strips(img, det.boxes, det.scores, det.part_scores, det.orientation,
                                         cut=final)[:2]
        matches.append((t, match_frame(t, boxes, scores)))
    ev = evaluate(matches).at()
    figures = {"examples": examples, "threshold": cut, "max_added_false": max_added_false,
               "held_out": {k: ev[k] for k in ("recall", "recall_invariant", "recall_variant",
                                               "false_per_frame", "frames")}}
    return out, figures
