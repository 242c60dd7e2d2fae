"""Axis-aligned boxes: overlap (IoU) and non-maximum suppression, vectorised.

Boxes are (n, 4) arrays ``left, top, width, height`` in the MOT convention of the files (a box
over 0-based columns c0..c1 has ``left = c0 + 1`` and ``width = c1 - c0 + 1``); IoU of such boxes is
the same whatever the origin, so it is computed on the corners as given.
"""

from __future__ import annotations

import numpy as np

__all__ = ["intersection_matrix", "iou_matrix", "iou", "nms", "suppress_contained"]


def intersection_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, m) float64 area of the overlap of every box of ``a`` (n, 4) with every box of ``b`` (m, 4)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    ax0, ay0 = a[:, 0:1], a[:, 1:2]
    ax1, ay1 = ax0 + a[:, 2:3], ay0 + a[:, 3:4]
    bx0, by0 = b[:, 0], b[:, 1]
    bx1, by1 = bx0 + b[:, 2], by0 + b[:, 3]
    iw = np.clip(np.minimum(ax1, bx1) - np.maximum(ax0, bx0), 0, None)
    ih = np.clip(np.minimum(ay1, by1) - np.maximum(ay0, by0), 0, None)
    return iw * ih


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of every box of ``a`` with every box of ``b``.

    Parameters
    ----------
    a : (n, 4)
    b : (m, 4)

    Returns
    -------
    (n, m) float64
        0 where boxes do not overlap (or a box is empty).
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    inter = intersection_matrix(a, b)
    union = (a[:, 2:3] * a[:, 3:4]) + (b[:, 2] * b[:, 3]) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(union > 0, inter / union, 0.0)
    return out


def iou(a, b) -> float:
    """IoU of two boxes."""
    return float(iou_matrix(np.asarray(a)[None], np.asarray(b)[None])[0, 0])


def _best_first(boxes, scores) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (n, 4) and scores (n,) as float64, and the order of the scores, best first (stable)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    return boxes, scores, np.argsort(-scores, kind="stable")


def nms(boxes: np.ndarray, scores: np.ndarray, *, threshold: float = 0.5, max_keep: int | None = None) -> np.ndarray:
    """Greedy non-maximum suppression.

    Parameters
    ----------
    boxes : (n, 4)
    scores : (n,)
    threshold : float
        A box is dropped when its IoU with a better kept box exceeds this.
    max_keep : int, optional

    Returns
    -------
    (k,) int64
        Indices of the kept boxes, best score first.
    """
    boxes, scores, order = _best_first(boxes, scores)
    x0, y0 = boxes[:, 0], boxes[:, 1]
    x1, y1 = x0 + boxes[:, 2], y0 + boxes[:, 3]
    area = boxes[:, 2] * boxes[:, 3]
    keep = []
    while order.size:
        i = order[0]
        keep.append(i)
        if max_keep is not None and len(keep) >= max_keep:
            break
        rest = order[1:]
        iw = np.clip(np.minimum(x1[i], x1[rest]) - np.maximum(x0[i], x0[rest]), 0, None)
        ih = np.clip(np.minimum(y1[i], y1[rest]) - np.maximum(y0[i], y0[rest]), 0, None)
        inter = iw * ih
        union = area[i] + area[rest] - inter
        overlap = np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
        order = rest[overlap <= threshold]
    return np.asarray(keep, dtype=np.int64)


def suppress_contained(boxes: np.ndarray, scores: np.ndarray, *, share: float, area_ratio: float = 1.2) -> np.ndarray:
    """Greedy suppression of boxes held inside better ones (after NMS, which lets a box through
    whatever share of it lies inside another as long as their IoU is low).

    Best score first, a box is dropped when at least ``share`` of its area lies inside a box kept
    before it (as good or better) of at least ``area_ratio`` times its area. Like :func:`nms` the boxes kept
    above a score are the same whatever the lowest score given: a box's fate depends on better ones
    only.

    Parameters
    ----------
    boxes : (n, 4)
    scores : (n,)
    share : float
        In (0, 1]: the share of a box inside the other for it to be dropped.
    area_ratio : float

    Returns
    -------
    (k,) int64
        Indices of the kept boxes, best score first.
    """
    if not 0 < share <= 1:
        raise ValueError(f"share must be in (0, 1], not {share}")
    boxes, scores, order = _best_first(boxes, scores)
    if len(order) < 2:
        return order.astype(np.int64)
    inside = intersection_matrix(boxes, boxes) / np.maximum(boxes[:, 2] * boxes[:, 3], 1e-12)[:, None]
    area = boxes[:, 2] * boxes[:, 3]
    # holds[i, j]: box j holds box i
    holds = (inside >= share) & (area[None, :] >= area_ratio * area[:, None])
    kept = np.zeros(len(boxes), bool)
    out = []
    for i in order:
        if not (holds[i] & kept).any():
            kept[i] = True
            out.append(i)
    return np.asarray(out, dtype=np.int64)
