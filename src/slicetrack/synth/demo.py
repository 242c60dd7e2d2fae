"""The demo cloud: a small pipe rack that ``slicetrack demo`` slices without downloading anything.

About 0.12 M points in 6 x 4 x 3 m: a floor, a wall, vertical pipes of several radii, a horizontal
run, an oblique pipe, a vessel, a box and a sphere, with 2 mm noise. Deterministic from the seed.
"""

from __future__ import annotations

import numpy as np

from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.geometry.sampling import box_surface, cylinder_surface, rectangle, sphere_surface

__all__ = ["demo_cloud", "demo_truth", "DEMO_CYLINDERS"]

#: The demo's cylinders: (p0, p1, radius).
DEMO_CYLINDERS = (
    ((1.0, 1.0, 0.0), (1.0, 1.0, 2.8), 0.05),
    ((1.6, 1.0, 0.0), (1.6, 1.0, 2.8), 0.10),
    ((2.4, 1.2, 0.0), (2.4, 1.2, 2.2), 0.15),
    ((0.5, 3.0, 1.2), (5.5, 3.0, 1.2), 0.08),
    ((0.5, 3.4, 2.0), (5.5, 3.4, 2.0), 0.04),
    ((3.5, 0.5, 0.2), (4.5, 1.5, 2.6), 0.06),
    ((4.8, 1.5, 0.0), (4.8, 1.5, 2.4), 0.45),
)


def demo_cloud(*, seed: int = 0, density: float = 4000.0, noise: float = 0.002) -> PointCloud:
    """The demo pipe rack.

    Parameters
    ----------
    seed : int
    density : float
        Points per square metre of surface.
    noise : float
        Standard deviation of Gaussian noise, metres.

    Returns
    -------
    PointCloud
        With an int32 ``instance`` field: 1.. for the cylinders of :data:`DEMO_CYLINDERS`, 0 else.
    """
    rng = np.random.default_rng(seed)
    parts, labels = [], []
    for k, (p0, p1, r) in enumerate(DEMO_CYLINDERS, start=1):
        pts = cylinder_surface(p0, p1, r, density, rng)
        parts.append(pts)
        labels.append(np.full(len(pts), k, dtype=np.int32))
    others = [
        rectangle((0, 0, 0), (6, 0, 0), (0, 4, 0), density / 4, rng),          # floor
        rectangle((0, 4, 0), (6, 0, 0), (0, 0, 3), density / 4, rng),          # back wall
        box_surface((3.0, 2.0, 0.0), (3.6, 2.5, 0.7), density, rng),            # a box (pump skid)
        sphere_surface((1.5, 2.2, 0.6), 0.3, density, rng),                     # a sphere
    ]
    for pts in others:
        parts.append(pts)
        labels.append(np.zeros(len(pts), dtype=np.int32))
    xyz = np.concatenate(parts)
    xyz += rng.normal(scale=noise, size=xyz.shape)
    return PointCloud.from_absolute(xyz, fields={"instance": np.concatenate(labels)}, source="demo")


def demo_truth() -> list[dict]:
    """The demo's cylinders as ``cylinders.json`` rows (the truth ``slicetrack demo`` scores against)."""
    from slicetrack.geometry.orientation import orientation_of

    rows = []
    for k, (p0, p1, r) in enumerate(DEMO_CYLINDERS, start=1):
        axis = np.subtract(p1, p0)
        rows.append({"id": k, "p0": list(map(float, p0)), "p1": list(map(float, p1)), "radius": float(r),
                     "orientation": orientation_of(axis, np.array([0.0, 0.0, 1.0])), "n_points": 0, "score": 1.0})
    return rows
