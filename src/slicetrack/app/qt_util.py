"""Small Qt helpers: numpy images to QImage, and a stable colour per track id."""

from __future__ import annotations

import numpy as np
from PySide6.QtGui import QColor, QImage

__all__ = ["to_qimage", "track_colour"]


def to_qimage(img: np.ndarray) -> QImage:
    """A deep-copied QImage of an (h, w) uint8 or (h, w, 3) RGB uint8 array."""
    img = np.ascontiguousarray(img)
    h, w = img.shape[:2]
    if img.ndim == 2:
        q = QImage(img.data, w, h, img.strides[0], QImage.Format.Format_Grayscale8)
    else:
        q = QImage(img.data, w, h, img.strides[0], QImage.Format.Format_RGB888)
    return q.copy()


def track_colour(tid: int) -> QColor:
    """A bright colour per track id (golden-angle hues), the same in every view."""
    return QColor.fromHsv(int((tid * 137.508) % 360), 200, 255)
