"""Single synthetic cylinders as a laser scanner sees them, for training patches.

A cylinder of given radius and length is sampled at a surface density, perforated by random holes,
kept only where one of the scanner positions sees it (the side facing the scanner; a cylinder hides
its own far side), thinned with the square of the distance to that scanner, and blurred by the
contract's noise (sigma = p/100 x radius). Local frame: the axis runs along +z from 0 to ``length``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slicetrack.errors import ParameterError, require_positive

__all__ = ["CylinderSpec", "synth_cylinder"]


@dataclass(frozen=True)
class CylinderSpec:
    """A synthetic cylinder.

    Parameters
    ----------
    radius, length : float
        Metres, > 0.
    density : float
        Points per square metre at the nearest scanner distance, > 0.
    noise_percent : float
        0 to 10, of the radius.
    holes : int
        Random holes (a perforated cylinder when > 0).
    scanners : int
        Scanner positions around it; 0 sees it from everywhere (an intact, complete shell).
    scanner_distance : float
        Distance of the scanners from the axis, metres (> radius).
    falloff : bool
        Thin the points with the square of their distance to the scanner.
    """

    radius: float
    length: float
    density: float = 30000.0
    noise_percent: float = 1.0
    holes: int = 0
    scanners: int = 1
    scanner_distance: float = 4.0
    falloff: bool = True

    def __post_init__(self) -> None:
        require_positive(self, ("radius", "length", "density"), what="cylinder")
        if not 0 <= self.noise_percent <= 10:
            raise ParameterError(f"cylinder noise {self.noise_percent}: must be within 0..10 percent")
        if self.holes < 0 or self.scanners < 0:
            raise ParameterError("cylinder holes and scanners must be >= 0")
        if self.scanner_distance <= self.radius:
            raise ParameterError(f"scanner distance {self.scanner_distance} must exceed the radius {self.radius}")


def synth_cylinder(spec: CylinderSpec, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Sample one cylinder.

    Returns
    -------
    points : (n, 3) float64
        In the local frame (axis +z from 0 to length).
    info : dict
        ``scanners`` (k, 3) positions, ``holes`` list of ``(t, phi, half_t, half_phi)``.
    """
    r, L = spec.radius, spec.length
    area = 2 * math.pi * r * L
    n = int(rng.poisson(area * spec.density))
    t = rng.uniform(0, L, n)
    phi = rng.uniform(0, 2 * math.pi, n)
    keep = np.ones(n, bool)
    holes = []
    for _ in range(spec.holes):
        hole = (rng.uniform(0, L), rng.uniform(0, 2 * math.pi), rng.uniform(0.02, max(0.03, 0.25 * L)),
                rng.uniform(0.15, 0.8))
        holes.append(hole)
        dphi = (phi - hole[1] + math.pi) % (2 * math.pi) - math.pi
        keep &= ((t - hole[0]) / hole[2]) ** 2 + (dphi / hole[3]) ** 2 > 1
    normal = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1)
    pts = np.stack([r * np.cos(phi), r * np.sin(phi), t], axis=1)
    scanners = np.zeros((spec.scanners, 3))
    if spec.scanners:
        az = rng.uniform(0, 2 * math.pi) + np.arange(spec.scanners) * 2 * math.pi / spec.scanners \
            + rng.normal(0, 0.3, spec.scanners)
        scanners = np.stack([spec.scanner_distance * np.cos(az), spec.scanner_distance * np.sin(az),
                             rng.uniform(-0.5, L + 0.5, spec.scanners)], axis=1)
        seen = np.zeros(n, bool)
        best = np.full(n, np.inf)
        for s in scanners:
            to = s - pts
            facing = np.einsum("ij,ij->i", to, normal) > 0
            dist = np.linalg.norm(to, axis=1)
            seen |= facing
            best = np.where(facing, np.minimum(best, dist), best)
        keep &= seen
        if spec.falloff:
            nearest = spec.scanner_distance - r
            keep &= rng.random(n) < np.minimum(1.0, (nearest / np.where(np.isfinite(best), best, 1e9)) ** 2)
    pts = pts[keep]
    if spec.noise_percent > 0:
        pts = pts + rng.normal(scale=spec.noise_percent / 100 * r, size=pts.shape)
    return pts, {"scanners": scanners, "holes": holes}
