"""The feature vectors of the MDP's learned decisions (paper 5.2.3 and Table 1).

* Positive state: the 6 values of eq. 4, MDP_Tracking's Active feature with the orientation label in
  the last place: ``[x / W, y / H, w / max_w, h / max_h, score / max_score, label]``.
* Offline state: the similarity of an Offline ingredient and a proposal, Table 1. Table 1 gives v1
  four values but lists five regions; we use all five, so the vector has 14 values:

  ====  =========================================================================================
  0-4   mean over the K templates of exp(-median FB error / 30) of the whole grid and of its left,
        right, upper and lower half (MDP_Tracking's transform of the FB error)
  5     mean of the median NCC of the patches around the matched points
  6     mean NCC between the proposal's patch and the patch of each predicted box
  7     mean height ratio (smaller over larger) of the proposal and each predicted box
  8     height ratio (smaller over larger) of the ingredient's last box and the proposal
  9     mean aspect ratio of the predicted boxes, as a similarity to the proposal's aspect
        (smaller over larger): a linear function can then rank pairs by it
  10    mean IoU of the proposal and each predicted box
  11    the proposal's score over the model's ``max_score``
  12    exp(-d / w): d the distance from the ingredient's centre moved by its linear velocity to the
        proposal's centre, w the ingredient's larger side
  13    1 when the orientation labels differ, else 0
  ====  =========================================================================================

The predicted boxes come from Lucas-Kanade flow from each stored template (its slice and box) to
the current slice with the points started on the proposal's box, as MDP_Tracking's
``LK_associate`` does.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from slicetrack.detection.template_tracker import TemplateTracker
from slicetrack.geometry.boxes import iou_matrix

__all__ = ["POSITIVE_DIM", "ASSOCIATION_DIM", "ASSOCIATION_NAMES", "positive_features",
           "association_features", "FB_FACTOR"]

POSITIVE_DIM = 6
ASSOCIATION_DIM = 14
#: MDP_Tracking's ``fb_factor``: FB errors enter the features as exp(-e / 30).
FB_FACTOR = 30.0
ASSOCIATION_NAMES = ("fb_all", "fb_left", "fb_right", "fb_upper", "fb_lower", "ncc_points", "ncc_boxes",
                     "height_ratio_predicted", "height_ratio_last", "aspect_similarity", "overlap",
                     "score", "distance", "label_difference")
_PATCH = 15


def positive_features(boxes: np.ndarray, scores: np.ndarray, variant: np.ndarray, *, image_size: tuple[int, int],
                      max_size: tuple[float, float], max_score: float) -> np.ndarray:
    """The Positive-state feature of each proposal (eq. 4).

    Parameters
    ----------
    boxes : (n, 4)
        ``left, top, width, height``.
    scores : (n,)
    variant : (n,) bool
        The proposals' orientation labels (the last value: 1 variant, 0 invariant).
    image_size : (W, H)
    max_size : (max_w, max_h)
        The largest ingredient sides the model saw in training, pixels.
    max_score : float

    Returns
    -------
    (n, 6) float64
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    out = np.empty((len(b), POSITIVE_DIM))
    out[:, 0] = b[:, 0] / image_size[0]
    out[:, 1] = b[:, 1] / image_size[1]
    out[:, 2] = b[:, 2] / max_size[0]
    out[:, 3] = b[:, 3] / max_size[1]
    out[:, 4] = np.asarray(scores, dtype=np.float64) / max_score
    out[:, 5] = np.asarray(variant, dtype=np.float64)
    return out


def _ratio(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return np.minimum(a, b) / np.maximum(np.maximum(a, b), 1e-9)


def _patch(img: np.ndarray, box) -> np.ndarray:
    """The box's patch resampled to 15 x 15, zero mean (for NCC)."""
    left, top, w, h = (float(x) for x in box)
    h_img, w_img = img.shape[:2]
    c0 = int(np.clip(np.floor(left - 1), 0, w_img - 1))
    r0 = int(np.clip(np.floor(top - 1), 0, h_img - 1))
    c1 = int(np.clip(np.ceil(left - 1 + w), c0 + 1, w_img))
    r1 = int(np.clip(np.ceil(top - 1 + h), r0 + 1, h_img))
    p = cv2.resize(img[r0:r1, c0:c1], (_PATCH, _PATCH), interpolation=cv2.INTER_AREA).astype(np.float64).ravel()
    return p - p.mean()


def _ncc(x: np.ndarray, y: np.ndarray) -> float:
    den = float(np.sqrt((x @ x) * (y @ y)))
    return float(x @ y) / den if den > 1e-9 else 0.0


def association_features(tracker: TemplateTracker, templates: Sequence[tuple[np.ndarray, tuple]],
                         current: np.ndarray, proposals: np.ndarray, scores: np.ndarray,
                         proposal_variant: np.ndarray, *, last_box: np.ndarray, predicted_centre: np.ndarray,
                         variant: bool, max_score: float) -> np.ndarray:
    """Table 1's 14 values between one Offline ingredient and each of a few proposals.

    Parameters
    ----------
    tracker : TemplateTracker
        Gives the flow (its LK parameters).
    templates : sequence of (image, box)
        The ingredient's stored templates: a prepared slice (:meth:`TemplateTracker.prepare`) and the
        ingredient's box in it; the last K Online frames.
    current : (H, W) uint8
        The prepared current slice.
    proposals : (m, 4)
        Candidate boxes in the current slice.
    scores : (m,)
    proposal_variant : (m,) bool
    last_box : (4,)
        The ingredient's last Online box.
    predicted_centre : (2,)
        Its centre moved to this frame by its linear velocity (x, y, 0-based pixels).
    variant : bool
        The ingredient's orientation label.
    max_score : float

    Returns
    -------
    (m, 14) float64
    """
    proposals = np.asarray(proposals, dtype=np.float64).reshape(-1, 4)
    m = len(proposals)
    out = np.zeros((m, ASSOCIATION_DIM))
    if m == 0:
        return out
    k = max(1, len(templates))
    for j, box in enumerate(proposals):
        fb = np.zeros(5)
        ncc_pts = ncc_box = h_ratio = aspect = overlap = 0.0
        d_patch = _patch(current, box)
        for img, tbox in templates:
            flow = tracker.flow(img, current, tbox, init=tuple(box))
            parts = [flow.median_fb(p) for p in ("all", "left", "right", "upper", "lower")]
            fb += np.exp(-np.asarray(parts) / FB_FACTOR)
            ok = flow.ok
            if ok.sum() >= tracker.params.min_points:
                ncc_pts += float(np.median(flow.ncc[ok]))
            step = tracker.box_from_flow(flow, tbox, current.shape)
            if step.box is None:
                continue
            pred = np.asarray(step.box)
            ncc_box += _ncc(d_patch, _patch(current, pred))
            h_ratio += float(_ratio(box[3], pred[3]))
            aspect += float(_ratio(box[3] / max(box[2], 1e-9), pred[3] / max(pred[2], 1e-9)))
            overlap += float(iou_matrix(pred[None], box[None])[0, 0])
        out[j, 0:5] = fb / k
        out[j, 5] = ncc_pts / k
        out[j, 6] = ncc_box / k
        out[j, 7] = h_ratio / k
        out[j, 9] = aspect / k
        out[j, 10] = overlap / k
    lb = np.asarray(last_box, dtype=np.float64)
    out[:, 8] = _ratio(lb[3], proposals[:, 3])
    out[:, 11] = np.asarray(scores, dtype=np.float64) / max_score
    centres = proposals[:, :2] - 1.0 + (proposals[:, 2:] - 1.0) / 2.0
    dist = np.linalg.norm(centres - np.asarray(predicted_centre, dtype=np.float64), axis=1)
    out[:, 12] = np.exp(-dist / max(float(lb[2:].max()), 1.0))
    out[:, 13] = (np.asarray(proposal_variant, dtype=bool) != bool(variant)).astype(np.float64)
    return out
