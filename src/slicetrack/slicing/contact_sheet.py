"""A grid of labelled thumbnails, for looking at many slices or patches at once."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

__all__ = ["contact_sheet"]


def contact_sheet(images: Sequence[np.ndarray], labels: Sequence[str] | None = None, *, columns: int = 4,
                  tile: int = 320, invert: bool = True, pad: int = 6) -> np.ndarray:
    """Lay images out on a grid, each scaled to fit a ``tile`` x ``tile`` cell, with a caption.

    Parameters
    ----------
    images : sequence of (h, w) uint8
    labels : sequence of str, optional
        One caption per image.
    columns : int
    tile : int
        Cell size in pixels.
    invert : bool
        Draw occupied pixels dark on white (easier to read than white on black for sparse slices).
    pad : int

    Returns
    -------
    (H, W, 3) uint8
        A BGR image for ``cv2.imwrite``.
    """
    n = len(images)
    if n == 0:
        raise ValueError("no image for a contact sheet")
    columns = max(1, min(columns, n))
    rows = (n + columns - 1) // columns
    cap = 22 if labels else 0
    cell_h = tile + cap
    sheet = np.full((rows * (cell_h + pad) + pad, columns * (tile + pad) + pad, 3), 255 if invert else 0,
                    dtype=np.uint8)
    for k, img in enumerate(images):
        r, c = divmod(k, columns)
        h, w = img.shape[:2]
        s = min(tile / max(h, 1), tile / max(w, 1))
        nh, nw = max(1, int(round(h * s))), max(1, int(round(w * s)))
        # INTER_AREA averages away thin structures when shrinking: take the max of each block instead
        if s < 1:
            k_ = int(np.ceil(1 / s))
            img = cv2.dilate(img, np.ones((k_, k_), np.uint8))
        small = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_NEAREST)
        if invert:
            small = 255 - small
        y0 = pad + r * (cell_h + pad) + cap
        x0 = pad + c * (tile + pad)
        oy, ox = (tile - nh) // 2, (tile - nw) // 2
        sheet[y0 + oy:y0 + oy + nh, x0 + ox:x0 + ox + nw] = small[..., None]
        cv2.rectangle(sheet, (x0, y0), (x0 + tile - 1, y0 + tile - 1), (200, 200, 200), 1)
        if labels:
            cv2.putText(sheet, str(labels[k]), (x0 + 2, y0 - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.5 if tile >= 240 else 0.4,
                        (40, 40, 40) if invert else (230, 230, 230), 1, cv2.LINE_AA)
    return sheet
