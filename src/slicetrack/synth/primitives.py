"""The solids a synthetic plant is made of, packed into flat arrays the ray caster reads.

Every solid is one row of :class:`PrimitiveTable`: a kind code, 16 float parameters, the instance
id its points get (> 0 for truth cylinders, 0 for everything else), a semantic class and the radius
that scales its points' noise (DESIGN.md section 3). Tubes may carry holes (perforation), listed in a
separate hole table by index range.

Parameter layouts (``params[k]``)
---------------------------------
``TUBE``   p0 (0:3), unit axis w (3:6), unit e1 (6:9), length 9, radius 10, first hole 11, holes 12
``DISC``   centre (0:3), unit normal (3:6), inner radius 6, outer radius 7
``BOX``    centre (0:3), half extents (3:6), local axes e1 (6:9), e2 (9:12), e3 (12:15)
``SPHERE`` centre (0:3), radius 3
``CONE``   p0 (0:3), unit axis w (3:6), length 6, radius at p0 7, radius at the far end 8

A hole of a tube is ``(t, s, half_t, half_s)``: an ellipse centred ``t`` metres along the axis and
``s`` metres of arc from ``e1`` (counter-clockwise about w), with half axes in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slicetrack.geometry.sampling import orthonormal_frame

__all__ = ["TUBE", "DISC", "BOX", "SPHERE", "CONE", "SEMANTIC", "PrimitiveTable", "N_PARAMS"]

TUBE, DISC, BOX, SPHERE, CONE = 0, 1, 2, 3, 4
N_PARAMS = 16

#: Semantic classes of the ``semantic`` point property (uint8), by name.
SEMANTIC = {
    "none": 0, "pipe": 1, "vessel": 2, "column": 3, "tank": 4, "elbow": 5, "tee": 6, "reducer": 7,
    "flange": 8, "cap": 9, "ibeam": 10, "platform": 11, "stairs": 12, "sphere": 13, "equipment": 14,
    "floor": 15, "wall": 16, "clutter": 17, "outlier": 18, "support": 19,
}


@dataclass
class PrimitiveTable:
    """A growing list of solids; :meth:`arrays` packs it for the ray caster."""

    kinds: list[int] = field(default_factory=list)
    params: list[np.ndarray] = field(default_factory=list)
    instance: list[int] = field(default_factory=list)
    semantic: list[int] = field(default_factory=list)
    noise_radius: list[float] = field(default_factory=list)
    holes: list[tuple[float, float, float, float]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.kinds)

    def _add(self, kind: int, values, *, instance: int, semantic: str, noise_radius: float) -> int:
        p = np.zeros(N_PARAMS)
        values = np.asarray(values, dtype=np.float64).ravel()
        p[: len(values)] = values
        self.kinds.append(kind)
        self.params.append(p)
        self.instance.append(int(instance))
        self.semantic.append(SEMANTIC[semantic])
        self.noise_radius.append(float(noise_radius))
        return len(self.kinds) - 1

    # ------------------------------------------------------------------ solids
    def tube(self, p0, p1, radius: float, *, instance: int = 0, semantic: str = "pipe",
             holes: list[tuple[float, float, float, float]] | None = None) -> int:
        """The lateral surface of a cylinder from ``p0`` to ``p1`` (open ends)."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        length = float(np.linalg.norm(p1 - p0))
        e1, _, w = orthonormal_frame(p1 - p0)
        first = len(self.holes)
        self.holes.extend(holes or [])
        return self._add(TUBE, [*p0, *w, *e1, length, radius, first, len(holes or [])], instance=instance,
                         semantic=semantic, noise_radius=radius)

    def disc(self, centre, normal, r_out: float, *, r_in: float = 0.0, semantic: str = "cap",
             noise_radius: float | None = None) -> int:
        """A flat annulus (a cap, a flange face)."""
        n = np.asarray(normal, float)
        n = n / np.linalg.norm(n)
        return self._add(DISC, [*np.asarray(centre, float), *n, r_in, r_out], instance=0, semantic=semantic,
                         noise_radius=r_out if noise_radius is None else noise_radius)

    def box(self, centre, half, axes=None, *, semantic: str = "equipment") -> int:
        """A box with half extents ``half`` along the rows of ``axes`` (identity by default)."""
        axes = np.eye(3) if axes is None else np.asarray(axes, float)
        return self._add(BOX, [*np.asarray(centre, float), *np.asarray(half, float), *axes.ravel()],
                         instance=0, semantic=semantic, noise_radius=0.1)

    def aabox(self, lo, hi, *, semantic: str = "equipment") -> int:
        """An axis-aligned box from corner ``lo`` to corner ``hi``."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        return self.box((lo + hi) / 2, np.abs(hi - lo) / 2, semantic=semantic)

    def sphere(self, centre, radius: float, *, semantic: str = "sphere") -> int:
        """A sphere."""
        return self._add(SPHERE, [*np.asarray(centre, float), radius], instance=0, semantic=semantic,
                         noise_radius=0.1)

    def cone(self, p0, p1, r0: float, r1: float, *, semantic: str = "reducer") -> int:
        """The lateral surface of a cone frustum (a reducer)."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        length = float(np.linalg.norm(p1 - p0))
        w = (p1 - p0) / length
        return self._add(CONE, [*p0, *w, length, r0, r1], instance=0, semantic=semantic,
                         noise_radius=max(r0, r1))

    # ------------------------------------------------------------------ bounds and packing
    def aabbs(self) -> np.ndarray:
        """(n, 6) axis-aligned bounds ``lo, hi`` of every solid."""
        out = np.zeros((len(self), 6))
        for k, (kind, p) in enumerate(zip(self.kinds, self.params)):
            if kind in (TUBE, CONE):
                p0, w = p[0:3], p[3:6]
                length = p[9] if kind == TUBE else p[6]
                r = p[10] if kind == TUBE else max(p[7], p[8])
                p1 = p0 + length * w
                ext = r * np.sqrt(np.clip(1 - w**2, 0, 1))
                lo, hi = np.minimum(p0, p1) - ext, np.maximum(p0, p1) + ext
            elif kind == DISC:
                c, n, r = p[0:3], p[3:6], p[7]
                ext = r * np.sqrt(np.clip(1 - n**2, 0, 1))
                lo, hi = c - ext, c + ext
            elif kind == BOX:
                c, h, axes = p[0:3], p[3:6], p[6:15].reshape(3, 3)
                ext = np.abs(axes.T) @ h
                lo, hi = c - ext, c + ext
            else:
                c, r = p[0:3], p[3]
                lo, hi = c - r, c + r
            out[k] = np.concatenate([lo, hi])
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The packed table: ``kind`` (n,) int32, ``params`` (n, 16), ``instance`` (n,) int32,
        ``semantic`` (n,) uint8, ``noise_radius`` (n,), ``holes`` (h, 4)."""
        return {
            "kind": np.asarray(self.kinds, dtype=np.int32),
            "params": np.asarray(self.params, dtype=np.float64).reshape(-1, N_PARAMS),
            "instance": np.asarray(self.instance, dtype=np.int32),
            "semantic": np.asarray(self.semantic, dtype=np.uint8),
            "noise_radius": np.asarray(self.noise_radius, dtype=np.float64),
            "holes": np.asarray(self.holes, dtype=np.float64).reshape(-1, 4),
        }
