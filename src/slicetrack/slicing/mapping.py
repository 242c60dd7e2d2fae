"""The pixel <-> world mapping of a slice sequence (the ``slices.json`` contract).

For a point ``p``: ``a = (p - o).u``, ``b = (p - o).v``, ``c = (p - o).d``. Frame ``i = 1..L`` is the
cross section at ``c_i = c_min + i * interval``; pixel ``(col, row)`` is
``col = floor((a - a_min) / pixel)``, ``row = floor((b_max - b) / pixel)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slicetrack.errors import SequenceError
from slicetrack.slicing.params import RenderSpec, SliceParams

__all__ = ["SliceMapping", "MAPPING_VERSION"]

#: Version of our additions to ``slices.json`` (the contract keys never change meaning).
MAPPING_VERSION = 1

_REQUIRED = ("axis", "u", "v", "origin", "a_min", "b_max", "pixel", "interval", "half_width", "c_min",
             "frames", "counts")


@dataclass(frozen=True)
class SliceMapping:
    """Geometry shared by every frame of one sequence.

    Attributes
    ----------
    axis, u, v : (3,) float64
        Slicing direction and image axes.
    origin : (3,) float64
        ``o`` of the contract: the cloud's origin.
    a_min, b_max, c_min, c_max : float
        Extent of the cloud in the (a, b, c) frame; ``a_max``/``b_min`` follow from the image size.
    pixel, interval, half_width : float
    frames : int
        ``L = floor((c_max - c_min) / interval)``.
    width, height : int
        Image size in pixels, the same for every frame.
    counts : tuple of int
        Points in each frame, length ``frames``.
    render : RenderSpec
    source : dict
        The cloud's path, point count and content hash.
    """

    axis: np.ndarray
    u: np.ndarray
    v: np.ndarray
    origin: np.ndarray
    a_min: float
    b_max: float
    c_min: float
    c_max: float
    pixel: float
    interval: float
    half_width: float
    frames: int
    width: int
    height: int
    counts: tuple[int, ...] = ()
    render: RenderSpec = field(default_factory=RenderSpec)
    source: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_bounds(cls, params: SliceParams, origin: np.ndarray, lo: np.ndarray, hi: np.ndarray, *,
                    counts: tuple[int, ...] = (), source: dict | None = None) -> "SliceMapping":
        """The mapping of a cloud whose (a, b, c) extent is ``lo``..``hi``.

        Parameters
        ----------
        params : SliceParams
        origin : (3,) float64
        lo, hi : (3,) float64
            Minimum and maximum of (a, b, c) over every point.
        """
        u, v, d = params.basis
        a_min, b_min, c_min = (float(x) for x in lo)
        a_max, b_max, c_max = (float(x) for x in hi)
        frames = int(np.floor((c_max - c_min) / params.interval))
        width = int(np.floor((a_max - a_min) / params.pixel)) + 1
        height = int(np.floor((b_max - b_min) / params.pixel)) + 1
        return cls(d, u, v, np.asarray(origin, dtype=np.float64), a_min, b_max, c_min, c_max, params.pixel,
                   params.interval, params.half_width, frames, width, height, tuple(counts), params.render,
                   dict(source or {}))

    @property
    def params(self) -> SliceParams:
        """The slicing parameters this mapping was made with."""
        return SliceParams(axis=tuple(self.axis), interval=self.interval, half_width=self.half_width,
                           pixel=self.pixel, render=self.render)

    # ------------------------------------------------------------------ geometry
    def frame_c(self, frame: int | np.ndarray) -> np.ndarray | float:
        """Position ``c_i = c_min + i * interval`` of frame ``i`` (1-based) along the axis."""
        return self.c_min + np.asarray(frame, dtype=np.float64) * self.interval

    def frame_of_c(self, c: np.ndarray | float) -> np.ndarray:
        """Frame (1-based) a position along the axis falls in, 0 when in no frame's neighbourhood."""
        c = np.asarray(c, dtype=np.float64)
        k = np.rint((c - self.c_min) / self.interval).astype(np.int64)
        inside = (k >= 1) & (k <= self.frames) & (np.abs(c - self.c_min - k * self.interval) <= self.half_width)
        return np.where(inside, k, 0)

    def world_to_abc(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) absolute points to (n, 3) (a, b, c)."""
        rel = np.asarray(points, dtype=np.float64) - self.origin
        return np.stack([rel @ self.u, rel @ self.v, rel @ self.axis], axis=-1)

    def world_to_pixel(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) absolute points to (n, 3) continuous ``(col, row, frame)``.

        ``floor`` of col and row is the pixel the contract puts the point in; ``frame`` is the
        continuous frame coordinate ``(c - c_min) / interval`` (round it for the nearest frame).
        """
        abc = self.world_to_abc(points)
        col = (abc[:, 0] - self.a_min) / self.pixel
        row = (self.b_max - abc[:, 1]) / self.pixel
        frame = (abc[:, 2] - self.c_min) / self.interval
        return np.stack([col, row, frame], axis=1)

    def pixel_to_world(self, col: np.ndarray | float, row: np.ndarray | float,
                       frame: np.ndarray | float) -> np.ndarray:
        """Continuous ``(col, row)`` of frame ``frame`` to absolute (..., 3) points on its plane.

        Integer ``col, row`` give the pixel's corner; add 0.5 for its centre.
        """
        col, row, frame = np.broadcast_arrays(np.asarray(col, float), np.asarray(row, float),
                                              np.asarray(frame, float))
        a = self.a_min + col * self.pixel
        b = self.b_max - row * self.pixel
        c = self.c_min + frame * self.interval
        return (self.origin + a[..., None] * self.u + b[..., None] * self.v + c[..., None] * self.axis)

    # ------------------------------------------------------------------ slices.json
    def to_json(self) -> dict:
        """The ``slices.json`` document."""
        vec = lambda x: [float(t) for t in x]  # noqa: E731
        return {
            "axis": vec(self.axis), "u": vec(self.u), "v": vec(self.v), "origin": vec(self.origin),
            "a_min": self.a_min, "b_max": self.b_max, "pixel": self.pixel, "interval": self.interval,
            "half_width": self.half_width, "c_min": self.c_min, "frames": self.frames,
            "counts": [int(c) for c in self.counts],
            "c_max": self.c_max, "width": self.width, "height": self.height,
            "render": self.render.to_json(), "source": self.source, "version": MAPPING_VERSION,
        }

    @classmethod
    def from_json(cls, data: dict, *, where: str = "slices.json") -> "SliceMapping":
        """Read a ``slices.json`` document, checking the contract keys."""
        missing = [k for k in _REQUIRED if k not in data]
        if missing:
            raise SequenceError(f"{where}: missing keys {missing}")
        try:
            arr = {k: np.asarray(data[k], dtype=np.float64) for k in ("axis", "u", "v", "origin")}
            for k, a in arr.items():
                if a.shape != (3,):
                    raise ValueError(f"{k} is not a 3-vector")
            frames = int(data["frames"])
            counts = tuple(int(c) for c in data["counts"])
            if len(counts) != frames:
                raise ValueError(f"counts has {len(counts)} entries for {frames} frames")
            pixel = float(data["pixel"])
            a_min, b_max = float(data["a_min"]), float(data["b_max"])
            width = int(data["width"]) if "width" in data else 0
            height = int(data["height"]) if "height" in data else 0
            render = RenderSpec.from_json(data.get("render") or {})
        except (TypeError, ValueError) as exc:
            raise SequenceError(f"{where}: {exc}") from None
        c_min, interval = float(data["c_min"]), float(data["interval"])
        return cls(arr["axis"], arr["u"], arr["v"], arr["origin"], a_min, b_max, c_min,
                   float(data.get("c_max", c_min + (frames + 0.5) * interval)), pixel, interval,
                   float(data["half_width"]), frames, width, height, counts, render,
                   dict(data.get("source") or {}))
