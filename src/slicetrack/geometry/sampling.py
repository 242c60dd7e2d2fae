"""Points on the surfaces of simple solids, at a given density (points per square metre).

The building blocks of the demo cloud and of the synthesiser: each function returns (n, 3)
float64 points with n drawn so the expected density is ``density``, deterministic for a given
``rng``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["orthonormal_frame", "cylinder_surface", "rectangle", "box_surface", "sphere_surface"]


def orthonormal_frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to ``axis`` and to each other, and the unit axis.

    Returns
    -------
    e1, e2, w : (3,) float64
    """
    w = np.asarray(axis, dtype=np.float64)
    w = w / np.linalg.norm(w)
    helper = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(w, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(w, e1), w


def _count(area: float, density: float, rng: np.random.Generator) -> int:
    return int(rng.poisson(max(area, 0.0) * density))


def cylinder_surface(p0, p1, radius: float, density: float, rng: np.random.Generator, *,
                     arc: tuple[float, float] = (0.0, 2 * np.pi)) -> np.ndarray:
    """Points on the lateral surface of a cylinder.

    Parameters
    ----------
    p0, p1 : (3,) array_like
        Axis end points.
    radius, density : float
    rng : numpy Generator
    arc : (float, float)
        Angular range of the surface kept, radians (a partial shell).

    Returns
    -------
    (n, 3) float64
    """
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    length = float(np.linalg.norm(p1 - p0))
    e1, e2, w = orthonormal_frame(p1 - p0)
    n = _count(length * radius * (arc[1] - arc[0]), density, rng)
    t = rng.uniform(0.0, length, n)
    phi = rng.uniform(arc[0], arc[1], n)
    return p0 + t[:, None] * w + radius * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)


def rectangle(corner, edge1, edge2, density: float, rng: np.random.Generator) -> np.ndarray:
    """Points on the parallelogram ``corner + s * edge1 + t * edge2``, s and t in [0, 1]."""
    corner, edge1, edge2 = (np.asarray(x, dtype=np.float64) for x in (corner, edge1, edge2))
    n = _count(float(np.linalg.norm(np.cross(edge1, edge2))), density, rng)
    s, t = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    return corner + s[:, None] * edge1 + t[:, None] * edge2


def box_surface(lo, hi, density: float, rng: np.random.Generator) -> np.ndarray:
    """Points on the six faces of the axis-aligned box ``lo``..``hi``."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    dx, dy, dz = np.diag(hi - lo)
    faces = [(lo, dx, dy), (lo + dz, dx, dy), (lo, dx, dz), (lo + dy, dx, dz), (lo, dy, dz), (lo + dx, dy, dz)]
    return np.concatenate([rectangle(c, a, b, density, rng) for c, a, b in faces])


def sphere_surface(centre, radius: float, density: float, rng: np.random.Generator) -> np.ndarray:
    """Points on a sphere."""
    n = _count(4 * np.pi * radius**2, density, rng)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return np.asarray(centre, dtype=np.float64) + radius * v
