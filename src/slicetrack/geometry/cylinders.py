"""Cylinders (axis end points and radius), the matching rule of evaluation, and frame crossing.

The contract (DESIGN.md section 3, "Cylinders" and "Matching"): a cylinder is its axis end points
``p0``, ``p1`` and its radius, in metres and in the input's coordinates. A detection matches a truth
cylinder when all four conditions hold, ``r`` being the truth radius:

1. their axes are within 5 degrees (either sense),
2. the radii differ by at most ``max(15 % of r, 0.01 m)``,
3. the detection's mid-point is within ``max(r / 2, 0.03 m)`` of the truth axis *line*,
4. projected on the truth axis, the two segments overlap by at least 50 % of their union.

Matching is one-to-one: among the admissible pairs, the number of matches is maximised and ties go
to the closer pairs (smaller angle, radius difference, offset and larger overlap). Evaluation and the
merging of cylinders across tile borders (section 6) use the same rule.

A cylinder *crosses at least n frames* of a slicing along unit ``d`` at ``interval`` when its
surface's extent along ``d``, ``|dz| + 2 r sqrt(1 - (dz / L)^2)`` (``dz`` the rise of the axis along
``d``, ``L`` its length), is at least ``n * interval``; with several slicing axes, the best counts.

This module imports only numpy and scipy (the geometry layer).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from slicetrack.errors import ParameterError

__all__ = [
    "ORIENTATION_LABELS", "MATCH_MAX_ANGLE_DEG", "MATCH_RADIUS_REL", "MATCH_RADIUS_ABS",
    "MATCH_OFFSET_REL", "MATCH_OFFSET_ABS", "MATCH_MIN_OVERLAP",
    "Cylinder", "cylinder_arrays", "pair_measures", "admissible_matrix", "cylinders_match",
    "match_cylinders", "as_direction", "crossing_extent", "crossing_extents", "crosses_frames",
    "perpendicular_basis",
]

#: Values of :attr:`Cylinder.orientation` ("" = not known / not labelled).
ORIENTATION_LABELS = ("invariant", "variant", "")

#: Matching rule (DESIGN.md section 3): largest angle between the axes, degrees.
MATCH_MAX_ANGLE_DEG = 5.0
#: Radius tolerance ``max(MATCH_RADIUS_REL * r, MATCH_RADIUS_ABS)``, r the truth radius.
MATCH_RADIUS_REL = 0.15
MATCH_RADIUS_ABS = 0.01
#: Largest distance of the detection's mid-point to the truth axis line: ``max(r * REL, ABS)``.
MATCH_OFFSET_REL = 0.5
MATCH_OFFSET_ABS = 0.03
#: Smallest overlap / union of the two segments along the truth axis.
MATCH_MIN_OVERLAP = 0.5

#: rounding allowance of the frame-crossing test, m
_EXTENT_EPS = 1e-9

_AXIS_NAMES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def _point(value: Any, name: str) -> np.ndarray:
    try:
        p = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(f"cylinder {name} {value!r}: expected three numbers") from None
    if p.shape != (3,):
        raise ParameterError(f"cylinder {name} {value!r}: expected three numbers, got {p.size}")
    if not np.all(np.isfinite(p)):
        raise ParameterError(f"cylinder {name} {value!r}: coordinates must be finite")
    p.flags.writeable = False
    return p


def _is_integral(value: Any) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return False
    return math.isfinite(value) and int(value) == value


@dataclass(frozen=True, eq=False)
class Cylinder:
    """One straight cylinder: axis end points and radius (metres, the input's coordinates).

    Attributes
    ----------
    id : int
        Its id in ``cylinders.json`` (detections) or the scene's instance id (truth).
    p0, p1 : (3,) float64
        Axis end points (read-only arrays); ``p0 != p1``.
    radius : float
        > 0.
    orientation : {"invariant", "variant", ""}
        Label against the slicing axis it was found along ("" when unknown, e.g. truth).
    n_points : int
        Points labelled with it (0 when unknown).
    score : float
        Confidence (1 for truth).

    Raises
    ------
    ParameterError
        A point that is not three finite numbers, ``p0 == p1``, a radius that is not a positive
        finite number, an unknown orientation, a negative ``n_points`` or a non-finite score.
    """

    id: int
    p0: np.ndarray
    p1: np.ndarray
    radius: float
    orientation: str = ""
    n_points: int = 0
    score: float = 1.0

    def __post_init__(self) -> None:
        p0, p1 = _point(self.p0, "p0"), _point(self.p1, "p1")
        object.__setattr__(self, "p0", p0)
        object.__setattr__(self, "p1", p1)
        if not float(np.linalg.norm(p1 - p0)) > 0.0:
            raise ParameterError(f"cylinder {self.id}: p0 == p1 {p0.tolist()}, the axis has no direction")
        try:
            radius = float(self.radius)
        except (TypeError, ValueError):
            raise ParameterError(f"cylinder {self.id}: radius {self.radius!r} is not a number") from None
        if not (math.isfinite(radius) and radius > 0):
            raise ParameterError(f"cylinder {self.id}: radius {self.radius!r} must be a positive number (m)")
        object.__setattr__(self, "radius", radius)
        if self.orientation not in ORIENTATION_LABELS:
            raise ParameterError(f"cylinder {self.id}: orientation {self.orientation!r}, "
                                 "expected invariant, variant or empty")
        if not _is_integral(self.id):
            raise ParameterError(f"cylinder id {self.id!r} is not an integer")
        object.__setattr__(self, "id", int(self.id))
        if not _is_integral(self.n_points) or self.n_points < 0:
            raise ParameterError(f"cylinder {self.id}: n_points {self.n_points!r} must be an integer >= 0")
        object.__setattr__(self, "n_points", int(self.n_points))
        try:
            score = float(self.score)
        except (TypeError, ValueError):
            raise ParameterError(f"cylinder {self.id}: score {self.score!r} is not a number") from None
        if not math.isfinite(score):
            raise ParameterError(f"cylinder {self.id}: score {self.score!r} is not finite")
        object.__setattr__(self, "score", score)

    # ------------------------------------------------------------------ derived
    @property
    def axis(self) -> np.ndarray:
        """(3,) float64: unit direction from ``p0`` to ``p1``."""
        d = self.p1 - self.p0
        return d / np.linalg.norm(d)

    @property
    def length(self) -> float:
        """Distance between the end points, m."""
        return float(np.linalg.norm(self.p1 - self.p0))

    @property
    def midpoint(self) -> np.ndarray:
        """(3,) float64: the middle of the axis."""
        return 0.5 * (self.p0 + self.p1)

    # ------------------------------------------------------------------ (de)serialisation
    def to_json(self) -> dict[str, Any]:
        """The row of ``cylinders.json``: ``id, p0, p1, radius, orientation, n_points, score``."""
        return {"id": self.id, "p0": self.p0.tolist(), "p1": self.p1.tolist(), "radius": self.radius,
                "orientation": self.orientation, "n_points": self.n_points, "score": self.score}

    @classmethod
    def from_json(cls, row: Mapping[str, Any]) -> Cylinder:
        """A cylinder from a ``cylinders.json`` row or a ``scene.json`` truth entry.

        ``id``, ``p0``, ``p1`` and ``radius`` are required; ``orientation`` (default ""),
        ``n_points`` (0) and ``score`` (1.0) are optional; other keys (``kind``, ``length``, ...)
        are ignored.

        Raises
        ------
        ParameterError
            A required key is missing or a value is invalid.
        """
        if not isinstance(row, Mapping):
            raise ParameterError(f"cylinder entry {row!r}: expected a mapping")
        missing = [k for k in ("id", "p0", "p1", "radius") if k not in row]
        if missing:
            raise ParameterError(f"cylinder entry {dict(row)!r}: missing {', '.join(missing)}")
        return cls(id=row["id"], p0=row["p0"], p1=row["p1"], radius=row["radius"],
                   orientation=row.get("orientation", "") or "", n_points=row.get("n_points", 0) or 0,
                   score=row.get("score", 1.0))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Cylinder):
            return NotImplemented
        return (self.id == other.id and np.array_equal(self.p0, other.p0) and np.array_equal(self.p1, other.p1)
                and self.radius == other.radius and self.orientation == other.orientation
                and self.n_points == other.n_points and self.score == other.score)

    def __hash__(self) -> int:
        return hash((self.id, tuple(self.p0.tolist()), tuple(self.p1.tolist()), self.radius))

    def __repr__(self) -> str:
        p0 = ", ".join(f"{v:.4g}" for v in self.p0)
        p1 = ", ".join(f"{v:.4g}" for v in self.p1)
        return (f"Cylinder(id={self.id}, p0=[{p0}], p1=[{p1}], radius={self.radius:.4g}, "
                f"orientation={self.orientation!r}, n_points={self.n_points}, score={self.score:.4g})")


def cylinder_arrays(cylinders: Sequence[Cylinder]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """End points and radii of cylinders stacked into arrays.

    Returns
    -------
    p0, p1 : (n, 3) float64
    radius : (n,) float64
    """
    n = len(cylinders)
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    p0 = np.stack([c.p0 for c in cylinders]).astype(np.float64)
    p1 = np.stack([c.p1 for c in cylinders]).astype(np.float64)
    radius = np.fromiter((c.radius for c in cylinders), dtype=np.float64, count=n)
    return p0, p1, radius


# ---------------------------------------------------------------------- matching
def _pair_terms(dp0: np.ndarray, dp1: np.ndarray, dr: np.ndarray, tp0: np.ndarray, tp1: np.ndarray,
                tr: np.ndarray, i: np.ndarray, j: np.ndarray) -> dict[str, np.ndarray]:
    """The four quantities of the rule for the pairs ``(i[k], j[k])``, each a (k,) array."""
    dvec = dp1[i] - dp0[i]
    da = dvec / np.linalg.norm(dvec, axis=1, keepdims=True)
    tvec = tp1[j] - tp0[j]
    tlen = np.linalg.norm(tvec, axis=1)
    ta = tvec / tlen[:, None]
    cos = np.abs(np.einsum("ij,ij->i", da, ta))
    angle = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    # detection ends in the truth axis coordinate s (0 at truth p0, tlen at p1)
    e0 = dp0[i] - tp0[j]
    e1 = dp1[i] - tp0[j]
    s0 = np.einsum("ij,ij->i", e0, ta)
    s1 = np.einsum("ij,ij->i", e1, ta)
    mid = 0.5 * (e0 + e1)
    along = 0.5 * (s0 + s1)
    offset = np.sqrt(np.clip(np.einsum("ij,ij->i", mid, mid) - along * along, 0.0, None))
    lo, hi = np.minimum(s0, s1), np.maximum(s0, s1)
    inter = np.clip(np.minimum(hi, tlen) - np.maximum(lo, 0.0), 0.0, None)
    union = np.maximum(hi, tlen) - np.minimum(lo, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        overlap = np.where(union > 0, inter / union, 0.0)
    return {"angle_deg": angle, "radius_diff": np.abs(dr[i] - tr[j]), "offset": offset, "overlap": overlap}


def pair_measures(det_p0: np.ndarray, det_p1: np.ndarray, det_radius: np.ndarray,
                  truth_p0: np.ndarray, truth_p1: np.ndarray, truth_radius: np.ndarray
                  ) -> dict[str, np.ndarray]:
    """The four quantities of the matching rule for every (detection, truth) pair (dense; for
    diagnostics: :func:`match_cylinders` computes them only for pairs with close axes and radii).

    Parameters
    ----------
    det_p0, det_p1 : (n, 3)
    det_radius : (n,)
    truth_p0, truth_p1 : (m, 3)
    truth_radius : (m,)

    Returns
    -------
    dict of (n, m) float64
        ``angle_deg`` between the axes (0..90, sense ignored); ``radius_diff`` = ``|r_d - r_t|``;
        ``offset`` = distance of the detection's mid-point to the truth axis line; ``overlap`` =
        overlap / union of the segments projected on the truth axis (0..1).
    """
    arrays = [np.asarray(a, np.float64).reshape(-1, 3) for a in (det_p0, det_p1)]
    tarrays = [np.asarray(a, np.float64).reshape(-1, 3) for a in (truth_p0, truth_p1)]
    dr = np.asarray(det_radius, np.float64).reshape(-1)
    tr = np.asarray(truth_radius, np.float64).reshape(-1)
    n, m = len(arrays[0]), len(tarrays[0])
    i, j = (g.ravel() for g in np.indices((n, m)))
    terms = _pair_terms(arrays[0], arrays[1], dr, tarrays[0], tarrays[1], tr, i, j)
    return {k: v.reshape(n, m) for k, v in terms.items()}


def _tolerances(truth_radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tr = np.asarray(truth_radius, np.float64)
    return (np.maximum(MATCH_RADIUS_REL * tr, MATCH_RADIUS_ABS),
            np.maximum(MATCH_OFFSET_REL * tr, MATCH_OFFSET_ABS))


#: pairs screened per block: bounds the (block, m) temporaries to a few tens of MB
_BLOCK_PAIRS = 1 << 21
#: cheap screen on the axes' cosine, a hair wider than the exact test on the angle
_COS_SCREEN = math.cos(math.radians(MATCH_MAX_ANGLE_DEG)) - 1e-9


def _admissible_pairs(detected: Sequence[Cylinder], truth: Sequence[Cylinder]
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All admissible pairs ``(i, j)`` and their closeness cost (in [0, 4]).

    Rows are screened in blocks on the two cheap conditions (axis angle, radius) against every
    truth; the mid-point offset and the overlap are computed only for the survivors.
    """
    n, m = len(detected), len(truth)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if n == 0 or m == 0:
        return empty
    dp0, dp1, dr = cylinder_arrays(detected)
    tp0, tp1, tr = cylinder_arrays(truth)
    da = (dp1 - dp0) / np.linalg.norm(dp1 - dp0, axis=1, keepdims=True)
    ta = (tp1 - tp0) / np.linalg.norm(tp1 - tp0, axis=1, keepdims=True)
    r_tol, d_tol = _tolerances(tr)
    rows, cols, costs = [], [], []
    block = max(1, _BLOCK_PAIRS // m)
    for start in range(0, n, block):
        stop = min(n, start + block)
        screen = ((np.abs(da[start:stop] @ ta.T) >= _COS_SCREEN)
                  & (np.abs(dr[start:stop, None] - tr[None, :]) <= r_tol[None, :]))
        i, j = np.nonzero(screen)
        if i.size == 0:
            continue
        i = i + start
        t = _pair_terms(dp0, dp1, dr, tp0, tp1, tr, i, j)
        ok = ((t["angle_deg"] <= MATCH_MAX_ANGLE_DEG) & (t["radius_diff"] <= r_tol[j])
              & (t["offset"] <= d_tol[j]) & (t["overlap"] >= MATCH_MIN_OVERLAP))
        # each term in [0, 1] for an admissible pair: the sum is in [0, 4]
        cost = (t["angle_deg"] / MATCH_MAX_ANGLE_DEG + t["radius_diff"] / r_tol[j] + t["offset"] / d_tol[j]
                + (1.0 - t["overlap"]))
        rows.append(i[ok])
        cols.append(j[ok])
        costs.append(cost[ok])
    if not rows:
        return empty
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(costs)


def admissible_matrix(detected: Sequence[Cylinder], truth: Sequence[Cylinder]) -> np.ndarray:
    """Which (detection, truth) pairs satisfy all four conditions of the matching rule.

    Returns
    -------
    (n, m) bool
    """
    out = np.zeros((len(detected), len(truth)), bool)
    i, j, _ = _admissible_pairs(detected, truth)
    out[i, j] = True
    return out


def cylinders_match(det: Cylinder, truth: Cylinder) -> bool:
    """Whether one detection satisfies the matching rule against one truth cylinder.

    The rule is not symmetric: the truth's radius sets the tolerances and its axis the line and the
    coordinate the overlap is measured along.
    """
    return bool(admissible_matrix([det], [truth])[0, 0])


def match_cylinders(detected: Sequence[Cylinder], truth: Sequence[Cylinder]) -> list[tuple[int, int]]:
    """One-to-one matching of detections to truth cylinders by the contract's rule.

    Among the admissible pairs (:func:`admissible_matrix`), the number of matches is maximised;
    among the matchings of that size, the summed closeness cost (angle / 5 degrees + radius
    difference / its tolerance + offset / its tolerance + 1 - overlap, each in [0, 1]) is the least,
    so a truth claimed by two detections goes to the closer one. Solved with
    :func:`scipy.optimize.linear_sum_assignment` on each connected group of admissible pairs, the
    pairs being found in vectorised blocks (thousands x thousands stay cheap).

    Parameters
    ----------
    detected, truth : sequence of Cylinder

    Returns
    -------
    list of (int, int)
        ``(detection index, truth index)`` — positions in the given sequences, not ids — sorted by
        detection index.
    """
    n, m = len(detected), len(truth)
    r, c, w = _admissible_pairs(detected, truth)
    if r.size == 0:
        return []
    from scipy.optimize import linear_sum_assignment
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    # connected groups of the bipartite graph (detections 0..n-1, truth n..n+m-1)
    graph = coo_matrix((np.ones(r.size), (r, c + n)), shape=(n + m, n + m))
    _, label = connected_components(graph, directed=False)
    group = label[r]
    order = np.argsort(group, kind="stable")
    r, c, w, group = r[order], c[order], w[order], group[order]
    bounds = np.flatnonzero(np.diff(group)) + 1
    out: list[tuple[int, int]] = []
    for gr, gc, gw in zip(np.split(r, bounds), np.split(c, bounds), np.split(w, bounds)):
        if gr.size == 1:
            out.append((int(gr[0]), int(gc[0])))
            continue
        ur, ir = np.unique(gr, return_inverse=True)
        uc, ic = np.unique(gc, return_inverse=True)
        # an inadmissible pair costs more than any full set of admissible ones (each <= 4)
        big = 4.0 * (min(ur.size, uc.size) + 1)
        mat = np.full((ur.size, uc.size), big)
        mat[ir, ic] = gw
        ai, aj = linear_sum_assignment(mat)
        keep = mat[ai, aj] < big
        out.extend((int(ur[a]), int(uc[b])) for a, b in zip(ai[keep], aj[keep]))
    out.sort()
    return out


# ---------------------------------------------------------------------- frames crossed
def as_direction(axis: Any) -> np.ndarray:
    """A direction as a unit (3,) float64 vector.

    Parameters
    ----------
    axis : (3,) array_like or str
        A non-zero finite 3-vector, or ``"x"``, ``"y"``, ``"z"`` (optionally signed, ``"-z"``).

    Raises
    ------
    ParameterError
        Anything else.
    """
    if isinstance(axis, str):
        text = axis.strip().lower()
        sign = -1.0 if text.startswith("-") else 1.0
        if text.lstrip("+-") not in _AXIS_NAMES:
            raise ParameterError(f"slicing axis {axis!r}: expected x, y, z or a 3-vector")
        vec = sign * np.asarray(_AXIS_NAMES[text.lstrip("+-")])
    else:
        vec = np.asarray(axis, dtype=np.float64).reshape(-1)
    norm = float(np.linalg.norm(vec)) if vec.shape == (3,) else 0.0
    if vec.shape != (3,) or not math.isfinite(norm) or norm < 1e-12:
        raise ParameterError(f"slicing axis {axis!r}: expected a non-zero finite 3-vector")
    return vec / norm


def crossing_extents(cylinders: Sequence[Cylinder], axis_dir: Any) -> np.ndarray:
    """Extent of each cylinder's surface along a slicing direction (vectorised
    :func:`crossing_extent`).

    Parameters
    ----------
    cylinders : sequence of Cylinder, length n
    axis_dir : (3,) array_like or {"x", "y", "z"}

    Returns
    -------
    (n,) float64
        ``|dz| + 2 r sqrt(1 - (dz / L)^2)``, m.
    """
    d = as_direction(axis_dir)
    p0, p1, r = cylinder_arrays(cylinders)
    vec = p1 - p0
    length = np.linalg.norm(vec, axis=1)
    dz = np.abs(vec @ d)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(length > 0, dz / length, 1.0)
    return dz + 2.0 * r * np.sqrt(np.clip(1.0 - ratio * ratio, 0.0, None))


def perpendicular_basis(axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each unit axis and to each other (a ring around a
    cylinder is ``r (cos t e1 + sin t e2)``).

    Parameters
    ----------
    axes : (3,) or (n, 3) float64
        Unit directions.

    Returns
    -------
    e1, e2 : arrays shaped like ``axes``
    """
    d = np.asarray(axes, dtype=np.float64)
    flat = d.reshape(-1, 3)
    helper = np.where(np.abs(flat[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    e1 = np.cross(flat, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(flat, e1)
    return e1.reshape(d.shape), e2.reshape(d.shape)


def crossing_extent(cyl: Cylinder, axis_dir: Any) -> float:
    """Extent of a cylinder's surface along a slicing direction, m.

    ``|dz| + 2 r sqrt(1 - (dz / L)^2)`` with ``dz`` the rise of the axis along the unit direction
    and ``L`` its length: the axis's own extent plus the cross section's (2 r for a cylinder
    perpendicular to the direction, 0 for one along it).

    Parameters
    ----------
    cyl : Cylinder
    axis_dir : (3,) array_like or {"x", "y", "z"}
        Slicing direction (any length, either sense).
    """
    return float(crossing_extents([cyl], axis_dir)[0])


def crosses_frames(cyl: Cylinder, axes: Sequence[Any] = ((0.0, 0.0, 1.0),), *, interval: float = 0.1,
                   n: int = 4) -> bool:
    """Whether a cylinder crosses at least ``n`` frames along the best of the slicing axes.

    Parameters
    ----------
    cyl : Cylinder
    axes : sequence of (3,) array_like or {"x", "y", "z"}
        The slicing directions (a single 3-vector or name is accepted too).
    interval : float
        Distance between frames, m (> 0).
    n : int
        Frames needed (>= 1).

    Returns
    -------
    bool
        ``max over axes of crossing_extent(cyl, axis) >= n * interval`` (up to 1e-9 m, so that an
        extent of exactly n intervals counts despite rounding).
    """
    if not (isinstance(interval, (int, float)) and math.isfinite(interval) and interval > 0):
        raise ParameterError(f"interval {interval!r}: must be a positive number (m)")
    if isinstance(axes, str) or (np.ndim(axes) == 1 and len(axes) == 3 and not isinstance(axes[0], str)):
        axes = [axes]
    if len(axes) == 0:
        raise ParameterError("slicing axes: none given")
    if not _is_integral(n) or n < 1:
        raise ParameterError(f"frames {n!r}: must be an integer >= 1")
    best = max(crossing_extent(cyl, a) for a in axes)
    return bool(best >= n * interval - _EXTENT_EPS)
