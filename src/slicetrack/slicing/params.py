"""Slicing parameters (paper section 4.1, defaults of 7.1) and how slice counts become grey levels."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slicetrack.errors import ParameterError, require_positive

__all__ = ["SliceParams", "RenderSpec", "parse_axis", "axis_basis", "AXIS_NAMES"]

#: Named axes accepted by :func:`parse_axis`.
AXIS_NAMES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def parse_axis(axis: str | tuple[float, float, float] | np.ndarray) -> tuple[float, float, float]:
    """A slicing direction as a unit 3-tuple.

    Parameters
    ----------
    axis : str or array_like of 3 floats
        ``"x"``, ``"y"``, ``"z"`` (optionally signed, ``"-z"``), ``"nx,ny,nz"``, or a 3-vector.

    Raises
    ------
    ParameterError
        Unknown name, not three numbers, non-finite, or of zero length.
    """
    if isinstance(axis, str):
        text = axis.strip().lower()
        sign = -1.0 if text.startswith("-") and text[1:] in AXIS_NAMES else 1.0
        name = text.lstrip("+-") if text.lstrip("+-") in AXIS_NAMES else None
        if name is not None:
            vec = sign * np.asarray(AXIS_NAMES[name])
        else:
            try:
                vec = np.asarray([float(w) for w in text.split(",")])
            except ValueError:
                raise ParameterError(f"axis {axis!r}: expected x, y, z or three numbers nx,ny,nz") from None
    else:
        vec = np.asarray(axis, dtype=np.float64).reshape(-1)
    if vec.shape != (3,):
        raise ParameterError(f"axis {axis!r}: expected three components, got {vec.size}")
    if not np.all(np.isfinite(vec)):
        raise ParameterError(f"axis {axis!r}: components must be finite")
    norm = float(np.linalg.norm(vec))
    if norm < 1e-12:
        raise ParameterError(f"axis {axis!r}: has zero length")
    return tuple(float(x) for x in vec / norm)  # type: ignore[return-value]


def axis_basis(d: tuple[float, float, float] | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The image axes of the contract (DESIGN.md section 3) for a unit slicing direction.

    If ``d`` is parallel to z, ``u = x`` and ``v = d x u`` (``d = +z`` gives ``v = y``: a map view);
    otherwise ``u = normalize(z x d)`` and ``v = d x u`` (v points up: side views stand upright).

    Returns
    -------
    u, v, d : (3,) float64 each
    """
    d = np.asarray(d, dtype=np.float64)
    norm = np.linalg.norm(d)
    if abs(norm - 1.0) > 1e-12:  # keep a unit axis bit-exact: it is compared across runs
        d = d / norm
    z = np.array([0.0, 0.0, 1.0])
    zd = np.cross(z, d)
    if np.linalg.norm(zd) < 1e-9:
        u = np.array([1.0, 0.0, 0.0])
    else:
        u = zd / np.linalg.norm(zd)
    v = np.cross(d, u)
    return u, v, d


@dataclass(frozen=True)
class RenderSpec:
    """How the number of points in a pixel becomes its grey level.

    Parameters
    ----------
    mode : {"log", "binary"}
        ``"log"``: one point gives ``floor_level``, ``saturate`` points or more give 255, logarithmic
        in between (dense surfaces and sparse far ones both stay visible). ``"binary"``: any point 255.
    saturate : int
        Count at which ``"log"`` reaches 255.
    floor_level : int
        Grey level of a single point (``"log"``); 0 is kept for empty pixels only.
    """

    mode: str = "log"
    saturate: int = 16
    floor_level: int = 64

    def __post_init__(self) -> None:
        if self.mode not in ("log", "binary"):
            raise ParameterError(f"render mode {self.mode!r}: expected 'log' or 'binary'")
        if not 2 <= self.saturate <= 255:
            raise ParameterError(f"render saturate {self.saturate}: expected 2..255")
        if not 1 <= self.floor_level <= 255:
            raise ParameterError(f"render floor_level {self.floor_level}: expected 1..255")

    def lut(self) -> np.ndarray:
        """(256,) uint8 grey level for a pixel count of 0..255 (higher counts clip to 255)."""
        k = np.arange(256, dtype=np.float64)
        if self.mode == "binary":
            out = np.where(k > 0, 255.0, 0.0)
        else:
            frac = np.log(np.clip(k, 1, self.saturate)) / math.log(self.saturate)
            out = np.where(k > 0, self.floor_level + (255 - self.floor_level) * frac, 0.0)
        return np.round(out).astype(np.uint8)

    def to_json(self) -> dict:
        """The ``render`` entry of ``slices.json``."""
        return {"mode": self.mode, "saturate": self.saturate, "floor_level": self.floor_level,
                "empty": 0, "description": (
                    "grey = 0 for no point; binary: 255 for any; log: floor_level + (255 - floor_level)"
                    " * log(min(count, saturate)) / log(saturate)")}

    @classmethod
    def from_json(cls, data: dict) -> "RenderSpec":
        """Inverse of :meth:`to_json`."""
        return cls(mode=data.get("mode", "log"), saturate=int(data.get("saturate", 16)),
                   floor_level=int(data.get("floor_level", 64)))


@dataclass(frozen=True)
class SliceParams:
    """Where to cut and how finely to render (paper 4.1; defaults from 7.1).

    Parameters
    ----------
    axis : str or 3-vector
        Slicing direction ``d``; normalised. ``"z"`` gives map views, anything else side views.
    interval : float
        Distance between consecutive cross sections along ``d``, metres (> 0).
    half_width : float
        Section neighbourhood delta: a frame holds the points within this distance of its plane,
        metres (> 0 and < interval / 2, so no point is in two frames).
    pixel : float
        Pixel size, metres (> 0).
    render : RenderSpec
        Count to grey-level mapping.
    """

    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    interval: float = 0.1
    half_width: float = 0.035
    pixel: float = 0.01
    render: RenderSpec = field(default_factory=RenderSpec)

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", parse_axis(self.axis))
        require_positive(self, ("interval", "half_width", "pixel"), unit="metres")
        if self.half_width >= self.interval / 2:
            raise ParameterError(
                f"half-width {self.half_width} must be below interval/2 = {self.interval / 2:g}, "
                "or a point would belong to two frames")

    @property
    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u, v, d)`` of the contract."""
        return axis_basis(self.axis)
