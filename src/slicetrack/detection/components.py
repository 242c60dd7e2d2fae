"""Connected components of binary slice images, with their boxes, in compiled passes.

OpenCV's ``connectedComponentsWithStats`` is about five times slower than ``connectedComponents``
on a slice (17 against 3 ms on a 1901 x 1531 px rack slice): its statistics take a slower path.
The detector labels each slice at eleven links and reads only boxes and pixel counts, so the labels
come from ``connectedComponents`` (the same algorithm, the same labels) and the boxes from one
compiled pass over the labels or over the occupied pixels.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

__all__ = ["label_components", "pixel_boxes"]


def label_components(binary: np.ndarray, *, stats: bool = True) -> tuple[int, np.ndarray, np.ndarray | None]:
    """8-connected components of a binary image: the labels ``cv2.connectedComponentsWithStats``
    gives, label for label, and its statistics of the foreground labels, value for value.

    Parameters
    ----------
    binary : (h, w) uint8
        Non-zero pixels are foreground.
    stats : bool
        Compute the statistics (one more pass over the image); None in their place when False.

    Returns
    -------
    n : int
        Labels, the background's 0 included.
    labels : (h, w) int32
    stats : (n - 1, 5) int32 or None
        ``left, top, width, height, area`` of labels 1 .. n - 1 (``cv2.CC_STAT_*`` order: OpenCV's
        rows 1 .. n - 1; the background's row is not computed).
    """
    img = np.ascontiguousarray(binary, np.uint8)
    n, labels = cv2.connectedComponents(img, connectivity=8, ltype=cv2.CV_32S)
    return int(n), labels, (_label_stats(labels, int(n)) if stats else None)


def pixel_boxes(labels: np.ndarray, n: int, ys: np.ndarray, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tight boxes of some pixels grouped by the label under them (the raw pixels of a dilated image,
    say).

    Parameters
    ----------
    labels : (h, w) int32
    n : int
        Labels in ``labels``, the background's 0 included.
    ys, xs : (m,) int
        Rows and columns of the pixels.

    Returns
    -------
    boxes : (n - 1, 4) int64
        ``x0, y0, x1, y1`` (exclusive ends) of labels 1 .. n - 1, in label order; meaningless where
        ``counts`` is 0.
    counts : (n - 1,) int64
        Pixels of each label.
    """
    return _pixel_boxes(np.ascontiguousarray(labels), int(n), np.ascontiguousarray(ys, np.int64),
                        np.ascontiguousarray(xs, np.int64))


@numba.njit(cache=True, nogil=True)
def _label_stats(labels, n):  # pragma: no cover - compiled
    h, w = labels.shape
    m = max(n - 1, 0)
    lo_x = np.full(m, w, np.int64)
    lo_y = np.full(m, h, np.int64)
    hi_x = np.full(m, -1, np.int64)
    hi_y = np.full(m, -1, np.int64)
    area = np.zeros(m, np.int64)
    for y in range(h):
        for x in range(w):
            k = labels[y, x] - 1
            if k < 0:                        # the background, most of a slice
                continue
            area[k] += 1
            if x < lo_x[k]:
                lo_x[k] = x
            if x > hi_x[k]:
                hi_x[k] = x
            if y < lo_y[k]:
                lo_y[k] = y
            hi_y[k] = y                      # rows come in order
    out = np.zeros((m, 5), np.int32)
    for k in range(m):
        out[k, 0] = lo_x[k]
        out[k, 1] = lo_y[k]
        out[k, 2] = hi_x[k] - lo_x[k] + 1
        out[k, 3] = hi_y[k] - lo_y[k] + 1
        out[k, 4] = area[k]
    return out


@numba.njit(cache=True, nogil=True)
def _pixel_boxes(labels, n, ys, xs):  # pragma: no cover - compiled
    m = max(n - 1, 0)
    boxes = np.empty((m, 4), np.int64)
    boxes[:, 0] = labels.shape[1]
    boxes[:, 1] = labels.shape[0]
    boxes[:, 2] = 0
    boxes[:, 3] = 0
    counts = np.zeros(m, np.int64)
    for i in range(len(ys)):
        k = labels[ys[i], xs[i]] - 1
        if k < 0:
            continue
        x, y = xs[i], ys[i]
        counts[k] += 1
        if x < boxes[k, 0]:
            boxes[k, 0] = x
        if y < boxes[k, 1]:
            boxes[k, 1] = y
        if x + 1 > boxes[k, 2]:
            boxes[k, 2] = x + 1
        if y + 1 > boxes[k, 3]:
            boxes[k, 3] = y + 1
    return boxes, counts
