"""CGAL's Efficient RANSAC (Schnabel, Wahl and Klein 2007) as a cylinder detector baseline.

The tool a user would pick instead of slicetrack (DESIGN.md section 5), run through the ``cgal``
PyPI package (the official SWIG bindings): ``pip install cgal``, or ``pip install -e '.[bench]'``
where the project declares that extra. Nothing here is imported by the package.

Pipeline: the points go into a ``CGAL.CGAL_Point_set_3.Point_set_3``; unoriented normals are
estimated by CGAL (``jet_estimate_normals``, k neighbours, or ``pca_estimate_normals``); then
``CGAL.CGAL_Shape_detection.efficient_RANSAC`` detects planes and cylinders together (planes on,
so floors and walls are taken by planes rather than by huge cylinders: what a user would do) and
labels each point with its shape's index. Each cylinder becomes a
:class:`slicetrack.geometry.cylinders.Cylinder`: the axis line and radius as CGAL reports them, the
ends at the extent of its assigned points along the axis.

Defaults (:class:`RansacParams`), set once from the scanner and noise, not tuned on a scene:
``epsilon`` 0.01 m (inlier distance), ``cluster_epsilon`` 0.06 m (about twice the point spacing at
5 m of a 0.3-degree scan), ``normal_threshold`` 0.9, ``probability`` 0.05, ``min_points`` 50, k 12
normal neighbours; cylinders with a radius above ``max_radius`` (3 m) are dropped.

The bindings expose no seed: CGAL's random sampling differs from run to run, and so do the shapes
(on the small preset, seed 3: 54 then 49 cylinders, the same recall 0.167).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from slicetrack.geometry.cylinders import Cylinder

__all__ = ["RansacParams", "efficient_ransac", "require_cgal", "parse_shape", "INSTALL_HINT"]

INSTALL_HINT = ("CGAL's Python bindings are not installed: run `.venv/bin/pip install cgal` "
                "(or `pip install -e '.[bench]'`) to benchmark Efficient RANSAC")

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:nan|inf)"
_CYL = re.compile(
    rf"Type:\s*cylinder\s+center:\s*\(\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*\)\s*"
    rf"axis:\s*\(\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*\)\s*radius:\s*({_NUM})\s*#Pts:\s*(\d+)")


@dataclass(frozen=True)
class RansacParams:
    """Options of :func:`efficient_ransac` (CGAL's parameter names).

    Attributes
    ----------
    epsilon : float
        Largest distance of an inlier to its shape, m.
    cluster_epsilon : float
        Largest spacing of the points of one connected shape, m.
    normal_threshold : float
        Smallest cosine between a point's normal and its shape's.
    probability : float
        Probability of missing the largest candidate shape (lower: slower, more thorough).
    min_points : int
        Smallest shape, points.
    planes : bool
        Detect planes too (their points are then no cylinder's).
    normals : {"jet", "pca"}
        CGAL's normal estimator.
    k : int
        Neighbours of the normal estimation.
    max_radius : float
        Cylinders with a larger radius are dropped, m.
    """

    epsilon: float = 0.01
    cluster_epsilon: float = 0.06
    normal_threshold: float = 0.9
    probability: float = 0.05
    min_points: int = 50
    planes: bool = True
    normals: str = "jet"
    k: int = 12
    max_radius: float = 3.0

    def __post_init__(self) -> None:
        if self.normals not in ("jet", "pca"):
            raise ValueError(f"normals {self.normals!r}: expected 'jet' or 'pca'")
        for name in ("epsilon", "cluster_epsilon", "probability", "max_radius"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"efficient RANSAC {name} {v!r}: must be a positive number")
        if self.min_points < 1 or self.k < 3:
            raise ValueError("efficient RANSAC min_points >= 1 and k >= 3")


def require_cgal() -> tuple[Any, Any, Any]:
    """The three CGAL modules used, or an ImportError telling how to install them."""
    try:
        from CGAL import CGAL_Point_set_processing_3, CGAL_Shape_detection
        from CGAL.CGAL_Point_set_3 import Point_set_3
    except ImportError as exc:
        raise ImportError(f"{INSTALL_HINT} ({exc})") from exc
    return Point_set_3, CGAL_Point_set_processing_3, CGAL_Shape_detection


def parse_shape(text: str) -> tuple[np.ndarray, np.ndarray, float, int] | None:
    """``(centre, axis, radius, n_points)`` of one cylinder as the bindings print it
    (``"Type: cylinder center: (x, y, z) axis: (ax, ay, az) radius:r #Pts: n"``), None for any
    other shape."""
    m = _CYL.search(text)
    if m is None:
        return None
    v = [float(g) for g in m.groups()[:7]]
    return np.array(v[:3]), np.array(v[3:6]), v[6], int(m.group(8))


def efficient_ransac(cloud: Any, *, params: RansacParams | None = None, stats: dict | None = None
                     ) -> list[Cylinder]:
    """Cylinders found by CGAL's Efficient RANSAC.

    Parameters
    ----------
    cloud : PointCloud or (N, 3) array_like
        A PointCloud (``xyz`` relative to ``origin``) or absolute coordinates.
    params : RansacParams, optional
    stats : dict, optional
        Filled with ``normals_s``, ``ransac_s``, ``shapes``, ``planes``, ``cylinders``.

    Returns
    -------
    list of Cylinder
        Ids 1..n in CGAL's order (largest first), in the input's coordinates; ``n_points`` and
        ``score`` its assigned points.

    Raises
    ------
    ImportError
        The ``cgal`` package is not installed (the message says how to install it).
    """
    import time

    p = params or RansacParams()
    Point_set_3, psp, sd = require_cgal()
    if hasattr(cloud, "xyz") and hasattr(cloud, "origin"):
        pts = np.asarray(cloud.xyz, dtype=np.float64)
        origin = np.asarray(cloud.origin, dtype=np.float64)
    else:
        pts = np.asarray(cloud, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points of shape {pts.shape}: expected (N, 3)")
        pts = pts[np.isfinite(pts).all(axis=1)]
        origin = np.floor(pts.min(axis=0)) if len(pts) else np.zeros(3)
        pts = pts - origin
    if len(pts) < p.min_points:
        return []
    ps = Point_set_3()
    ps.insert_range(pts.ravel().tolist())
    ps.add_normal_map()
    t = time.perf_counter()
    if p.normals == "jet":
        psp.jet_estimate_normals(ps, p.k)
    else:
        psp.pca_estimate_normals(ps, p.k)
    t_normals = time.perf_counter() - t
    labels_map = ps.add_int_map("shape")
    t = time.perf_counter()
    shapes = sd.efficient_RANSAC(ps, labels_map, min_points=p.min_points, epsilon=p.epsilon,
                                 cluster_epsilon=p.cluster_epsilon, normal_threshold=p.normal_threshold,
                                 probability=p.probability, planes=p.planes, cylinders=True)
    t_ransac = time.perf_counter() - t
    labels = np.fromiter(ps.range(labels_map), dtype=np.int64, count=ps.size())
    order = np.argsort(labels, kind="stable")
    sorted_labels = labels[order]
    out: list[Cylinder] = []
    n_planes = 0
    for s, text in enumerate(shapes):
        parsed = parse_shape(text)
        if parsed is None:
            n_planes += "plane" in text
            continue
        centre, axis, radius, _ = parsed
        norm = float(np.linalg.norm(axis))
        if not (np.all(np.isfinite(centre)) and norm > 0 and math.isfinite(radius)
                and 0 < radius <= p.max_radius):
            continue
        axis = axis / norm
        lo, hi = np.searchsorted(sorted_labels, [s, s + 1])
        mine = pts[order[lo:hi]]
        if len(mine) < 2:
            continue
        t_along = (mine - centre) @ axis
        t0, t1 = float(t_along.min()), float(t_along.max())
        if not t1 > t0:
            continue
        out.append(Cylinder(len(out) + 1, centre + t0 * axis + origin, centre + t1 * axis + origin, radius,
                            n_points=len(mine), score=float(len(mine))))
    if stats is not None:
        stats.update(normals_s=round(t_normals, 3), ransac_s=round(t_ransac, 3), shapes=len(shapes),
                     planes=int(n_planes), cylinders=len(out))
    return out
