"""Point clouds of everything a slice shows that is not a straight cylinder: the negatives.

Planes and platforms, boxes, spheres (they cut into circles), I-beams and other strips (the paper's
main false alarm, Fig. 14), elbows (torus sections), flanges, clutter and empty background. Each
sampler returns (n, 3) points centred near the origin and a scale (metres) for the patch index.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from slicetrack.geometry.sampling import box_surface, cylinder_surface, rectangle, sphere_surface

__all__ = ["NEGATIVE_KINDS", "sample_negative", "torus_surface"]


def torus_surface(bend: float, radius: float, angle: float, density: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Points on a torus section (an elbow): tube ``radius`` swept ``angle`` radians on a circle of
    radius ``bend`` in the x-y plane, area-uniform."""
    area = angle * bend * 2 * math.pi * radius
    n = int(rng.poisson(area * density))
    # area element (bend + r cos v): rejection-sample v
    v = rng.uniform(0, 2 * math.pi, 3 * n + 10)
    accept = rng.uniform(0, bend + radius, len(v)) < bend + radius * np.cos(v)
    v = v[accept][:n]
    u = rng.uniform(0, angle, len(v))
    rho = bend + radius * np.cos(v)
    return np.stack([rho * np.cos(u), rho * np.sin(u), radius * np.sin(v)], axis=1)


def _plane(rng, density):
    a, b = rng.uniform(0.3, 3.0, 2)
    return rectangle((-a / 2, -b / 2, 0), (a, 0, 0), (0, b, 0), density, rng), max(a, b)


def _box(rng, density):
    s = rng.uniform(0.1, 1.5, 3)
    return box_surface(-s / 2, s / 2, density, rng), float(s.max())


def _sphere(rng, density):
    r = float(rng.choice([rng.uniform(0.02, 0.2), rng.uniform(0.2, 1.5)]))
    return sphere_surface((0, 0, 0), r, density, rng), r


def _ibeam(rng, density):
    length = rng.uniform(0.8, 3.0)
    depth, width, t = rng.uniform(0.1, 0.45), rng.uniform(0.08, 0.3), 0.012
    parts = [box_surface((-length / 2, -t / 2, -depth / 2), (length / 2, t / 2, depth / 2), density, rng),
             box_surface((-length / 2, -width / 2, depth / 2 - t), (length / 2, width / 2, depth / 2), density, rng),
             box_surface((-length / 2, -width / 2, -depth / 2), (length / 2, width / 2, -depth / 2 + t), density, rng)]
    return np.concatenate(parts), depth


def _strip(rng, density):
    length, w, h = rng.uniform(1.0, 3.0), rng.uniform(0.05, 0.4), rng.uniform(0.005, 0.08)
    return box_surface((-length / 2, -w / 2, -h / 2), (length / 2, w / 2, h / 2), density, rng), w


def _elbow(rng, density):
    r = float(rng.uniform(0.02, 0.3))
    bend = r * rng.uniform(1.2, 3.0)
    pts = torus_surface(bend, r, math.radians(rng.choice([45.0, 90.0])), density, rng)
    return pts - [bend * 0.7, bend * 0.3, 0], r


def _flange(rng, density):
    r = float(rng.uniform(0.02, 0.3))
    rf = r + max(0.025, 0.6 * r)
    length = max(0.04, 0.5 * r)
    parts = [cylinder_surface((0, 0, -length / 2), (0, 0, length / 2), rf, density, rng)]
    for z in (-length / 2, length / 2):
        ring = rectangle((-rf, -rf, z), (2 * rf, 0, 0), (0, 2 * rf, 0), density, rng)
        rr = np.hypot(ring[:, 0], ring[:, 1])
        parts.append(ring[(rr <= rf) & (rr >= r)])
    stub = rng.uniform(0.05, 0.3)   # the pipe stubs either side are short: a flange, not a run
    parts += [cylinder_surface((0, 0, length / 2), (0, 0, length / 2 + stub), r, density, rng),
              cylinder_surface((0, 0, -length / 2 - stub), (0, 0, -length / 2), r, density, rng)]
    return np.concatenate(parts), rf


def _clutter(rng, density):
    parts = []
    for _ in range(int(rng.integers(2, 7))):
        c = rng.uniform(-0.6, 0.6, 3)
        if rng.random() < 0.5:
            s = rng.uniform(0.03, 0.3, 3)
            parts.append(box_surface(c - s / 2, c + s / 2, density, rng))
        else:
            parts.append(sphere_surface(c, rng.uniform(0.02, 0.2), density, rng))
    parts.append(rng.uniform(-0.7, 0.7, (int(rng.integers(20, 200)), 3)))
    return np.concatenate(parts), 1.2


def _empty(rng, density):
    return rng.uniform(-1.0, 1.0, (int(rng.integers(0, 25)), 3)), 2.0


#: Negative kinds and their samplers ``f(rng, density) -> (points, scale)``.
NEGATIVE_KINDS: dict[str, Callable] = {
    "plane": _plane, "box": _box, "sphere": _sphere, "ibeam": _ibeam, "strip": _strip,
    "elbow": _elbow, "flange": _flange, "clutter": _clutter, "empty": _empty,
}


def sample_negative(kind: str, rng: np.random.Generator, *, density: float,
                    noise: float = 0.002) -> tuple[np.ndarray, float]:
    """Points of one negative object, rotated at random, with Gaussian noise of ``noise`` metres."""
    pts, scale = NEGATIVE_KINDS[kind](rng, density)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    pts = pts @ rot.T
    if noise > 0 and len(pts):
        pts = pts + rng.normal(scale=noise, size=pts.shape)
    return pts, float(scale)
