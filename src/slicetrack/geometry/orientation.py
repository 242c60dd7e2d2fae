"""The orientation class of a cylinder against a slicing axis (DESIGN.md section 3).

Invariant when the angle between the cylinder's axis and the slicing direction is at most 70
degrees (the cut is a closed circle or ellipse whose box keeps its aspect from frame to frame),
variant above (an open strip whose width changes, paper 5.2.3).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ORIENTATION_LIMIT_DEG", "axis_angle_deg", "orientation_of"]

#: The limit, in degrees, between invariant and variant cuts.
ORIENTATION_LIMIT_DEG = 70.0


def axis_angle_deg(axis: np.ndarray, slicing_axis: np.ndarray) -> np.ndarray:
    """Angle in degrees (0..90) between cylinder axes and a slicing direction.

    Parameters
    ----------
    axis : (3,) or (n, 3)
        Cylinder axis directions (any length, either sense).
    slicing_axis : (3,)
    """
    a = np.asarray(axis, dtype=np.float64)
    d = np.asarray(slicing_axis, dtype=np.float64)
    cos = np.abs(a @ d) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(d))
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def orientation_of(axis: np.ndarray, slicing_axis: np.ndarray) -> str:
    """``"invariant"`` or ``"variant"`` for one cylinder axis."""
    return "invariant" if float(axis_angle_deg(axis, slicing_axis)) <= ORIENTATION_LIMIT_DEG else "variant"
