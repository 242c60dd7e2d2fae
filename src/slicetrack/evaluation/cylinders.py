"""How good detected cylinders are: the paper's ratios (7.2) against truth cylinders.

Detections are matched one-to-one to the truth by the contract's rule
(:func:`slicetrack.geometry.cylinders.match_cylinders`). With ``N_T`` truth cylinders, ``N_R`` of
them matched (recognised) and ``N_F`` detections matched to none (false):
recall ``N_R / N_T``, error ``N_F / N_T``, precision ``N_R / (N_R + N_F)``.

Two scopes are reported:

* **strict**: the truth is restricted to the cylinders that cross at least ``min_frames`` frames
  (4) along the best slicing axis (:func:`~slicetrack.geometry.cylinders.crosses_frames`): what a
  slice tracker can be asked to find. A detection matched to a truth cylinder outside that set is
  neither recognised nor false (it is *ignored*).
* **all**: every truth cylinder counts.

Each scope is broken down by the orientation of the truth cylinder against the first slicing axis
(invariant / variant, the 70-degree rule of
:func:`~slicetrack.geometry.orientation.orientation_of`) and by radius band. In a group, ``N_T``
and ``N_R`` count the group's truth cylinders, ``N_F`` the false detections whose own axis and
radius fall in the group (a false detection has no truth to borrow them from).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slicetrack.datasets.cylinders_file import read_cylinders, read_truth_cylinders
from slicetrack.errors import ParameterError
from slicetrack.evaluation.proposals import RADIUS_BANDS
from slicetrack.geometry.cylinders import (Cylinder, as_direction, crossing_extents, cylinder_arrays,
                                           match_cylinders)
from slicetrack.geometry.orientation import ORIENTATION_LIMIT_DEG, axis_angle_deg

__all__ = ["Ratios", "Breakdown", "CylinderEvaluation", "evaluate_cylinders", "format_report",
           "evaluate_files", "band_label"]

_Z = ((0.0, 0.0, 1.0),)


@dataclass(frozen=True)
class Ratios:
    """Counts and ratios of one group (paper 7.2).

    Attributes
    ----------
    n_truth : int
        ``N_T``.
    n_recognised : int
        ``N_R``: truth cylinders matched by a detection.
    n_false : int
        ``N_F``: detections matched to no truth cylinder.
    """

    n_truth: int
    n_recognised: int
    n_false: int

    @property
    def recall(self) -> float:
        """``N_R / N_T`` (NaN without truth)."""
        return self.n_recognised / self.n_truth if self.n_truth else math.nan

    @property
    def error(self) -> float:
        """``N_F / N_T`` (NaN without truth)."""
        return self.n_false / self.n_truth if self.n_truth else math.nan

    @property
    def precision(self) -> float:
        """``N_R / (N_R + N_F)`` (NaN without either)."""
        total = self.n_recognised + self.n_false
        return self.n_recognised / total if total else math.nan

    def as_dict(self) -> dict[str, Any]:
        """Counts and ratios, NaN as None (JSON-ready)."""
        def r(v: float) -> float | None:
            return None if math.isnan(v) else round(v, 6)
        return {"n_truth": self.n_truth, "n_recognised": self.n_recognised, "n_false": self.n_false,
                "recall": r(self.recall), "error": r(self.error), "precision": r(self.precision)}


@dataclass(frozen=True)
class Breakdown:
    """The ratios of one scope: in total, per orientation and per radius band.

    Attributes
    ----------
    total : Ratios
    by_orientation : dict of str to Ratios
        ``"invariant"`` and ``"variant"`` against the first slicing axis.
    by_radius : dict of str to Ratios
        Per radius band, labelled by :func:`band_label` (``"<0.03"``, ``"0.03-0.1"``, ...).
    """

    total: Ratios
    by_orientation: dict[str, Ratios] = field(hash=False)
    by_radius: dict[str, Ratios] = field(hash=False)

    def as_dict(self) -> dict[str, Any]:
        return {"total": self.total.as_dict(),
                "by_orientation": {k: v.as_dict() for k, v in self.by_orientation.items()},
                "by_radius": {k: v.as_dict() for k, v in self.by_radius.items()}}


@dataclass(frozen=True)
class CylinderEvaluation:
    """The result of :func:`evaluate_cylinders`.

    Attributes
    ----------
    strict, all : Breakdown
        Truth restricted to the cylinders crossing at least ``min_frames`` frames; every truth.
    matches : tuple of (int, int)
        ``(detection id, truth id)`` of the one-to-one matching.
    missed : tuple of int
        Ids of truth cylinders no detection matches (``missed_strict`` those of them that count
        in the strict scope).
    false_ids : tuple of int
        Ids of detections matched to no truth cylinder.
    ignored_ids : tuple of int
        Ids of detections matched to a truth cylinder outside the strict set (neither recognised
        nor false there; recognised in the "all" scope).
    not_counted : tuple of int
        Ids of the truth cylinders outside the strict set.
    n_detected : int
    slicing_axes : tuple of (float, float, float)
        Unit slicing directions; the first sets the orientation classes.
    interval : float
    min_frames : int
    """

    strict: Breakdown
    all: Breakdown
    matches: tuple[tuple[int, int], ...]
    missed: tuple[int, ...]
    missed_strict: tuple[int, ...]
    false_ids: tuple[int, ...]
    ignored_ids: tuple[int, ...]
    not_counted: tuple[int, ...]
    n_detected: int
    slicing_axes: tuple[tuple[float, float, float], ...]
    interval: float
    min_frames: int

    def as_dict(self) -> dict[str, Any]:
        """Everything, JSON-ready."""
        return {"strict": self.strict.as_dict(), "all": self.all.as_dict(),
                "matches": [list(m) for m in self.matches], "missed": list(self.missed),
                "missed_strict": list(self.missed_strict), "false_ids": list(self.false_ids),
                "ignored_ids": list(self.ignored_ids), "not_counted": list(self.not_counted),
                "n_detected": self.n_detected, "slicing_axes": [list(a) for a in self.slicing_axes],
                "interval": self.interval, "min_frames": self.min_frames}


def band_label(lo: float, hi: float) -> str:
    """``"<0.03"``, ``"0.03-0.1"``, ``">=0.3"``: the label of the radius band [lo, hi), m."""
    if lo <= 0:
        return f"<{hi:g}"
    if not math.isfinite(hi):
        return f">={lo:g}"
    return f"{lo:g}-{hi:g}"


def _as_cylinders(items: Sequence[Cylinder | Mapping[str, Any]]) -> list[Cylinder]:
    return [c if isinstance(c, Cylinder) else Cylinder.from_json(c) for c in items]


def _breakdown(truth_in: np.ndarray, truth_hit: np.ndarray, truth_variant: np.ndarray, truth_band: np.ndarray,
               false_variant: np.ndarray, false_band: np.ndarray, labels: list[str]) -> Breakdown:
    def ratios(tsel: np.ndarray, fsel: np.ndarray) -> Ratios:
        return Ratios(int(tsel.sum()), int((tsel & truth_hit).sum()), int(fsel.sum()))

    everything = np.ones(len(false_variant), bool)
    return Breakdown(
        total=ratios(truth_in, everything),
        by_orientation={"invariant": ratios(truth_in & ~truth_variant, ~false_variant),
                        "variant": ratios(truth_in & truth_variant, false_variant)},
        by_radius={lab: ratios(truth_in & (truth_band == k), false_band == k) for k, lab in enumerate(labels)})


def evaluate_cylinders(detected: Sequence[Cylinder | Mapping[str, Any]],
                       truth: Sequence[Cylinder | Mapping[str, Any]], *,
                       slicing_axes: Sequence[Any] = _Z, interval: float = 0.1, min_frames: int = 4,
                       radius_bands: Sequence[tuple[float, float]] = RADIUS_BANDS) -> CylinderEvaluation:
    """Match detections to truth cylinders and compute the paper's ratios (7.2).

    Parameters
    ----------
    detected, truth : sequence of Cylinder or of cylinders.json rows
    slicing_axes : sequence of (3,) array_like or {"x", "y", "z"}
        The directions the cloud was sliced along; the first sets the orientation classes.
    interval : float
        Distance between frames, m.
    min_frames : int
        Frames a truth cylinder must cross to count in the strict scope.
    radius_bands : sequence of (lo, hi)
        Radius bands [lo, hi) of the breakdown, m.

    Returns
    -------
    CylinderEvaluation

    Raises
    ------
    ParameterError
        A bad axis, interval or frame count, or an invalid cylinder row.
    """
    if isinstance(slicing_axes, str) or (np.ndim(slicing_axes) == 1 and len(slicing_axes) == 3
                                         and not isinstance(slicing_axes[0], str)):
        slicing_axes = [slicing_axes]
    axes = tuple(tuple(float(v) for v in as_direction(a)) for a in slicing_axes)
    if not axes:
        raise ParameterError("slicing axes: none given")
    if isinstance(interval, bool) or not isinstance(interval, (int, float)) or not (math.isfinite(interval)
                                                                                  and interval > 0):
        raise ParameterError(f"interval {interval!r}: must be a positive number (m)")
    if isinstance(min_frames, bool) or not isinstance(min_frames, (int, np.integer)) or min_frames < 1:
        raise ParameterError(f"min-frames {min_frames!r}: must be an integer >= 1")
    det = _as_cylinders(detected)
    tru = _as_cylinders(truth)
    bands = [(float(lo), float(hi)) for lo, hi in radius_bands]
    labels = [band_label(lo, hi) for lo, hi in bands]

    pairs = match_cylinders(det, tru)
    det_hit = np.zeros(len(det), bool)
    truth_hit = np.zeros(len(tru), bool)
    det_truth = np.full(len(det), -1)
    for i, j in pairs:
        det_hit[i], truth_hit[j], det_truth[i] = True, True, j

    # which truth counts in the strict scope: best extent over the axes
    if tru:
        extent = np.max(np.stack([crossing_extents(tru, a) for a in axes]), axis=0)
        counts = extent >= min_frames * interval - 1e-9
    else:
        counts = np.zeros(0, bool)

    def classes(cyls: list[Cylinder]) -> tuple[np.ndarray, np.ndarray]:
        if not cyls:
            return np.zeros(0, bool), np.zeros(0, int)
        p0, p1, r = cylinder_arrays(cyls)
        variant = axis_angle_deg(p1 - p0, np.asarray(axes[0])) > ORIENTATION_LIMIT_DEG
        band = np.full(len(cyls), -1)
        for k, (lo, hi) in enumerate(bands):
            band[(r >= lo) & (r < hi)] = k
        return variant, band

    t_var, t_band = classes(tru)
    d_var, d_band = classes(det)
    false = ~det_hit
    strict = _breakdown(counts, truth_hit, t_var, t_band, d_var[false], d_band[false], labels)
    every = _breakdown(np.ones(len(tru), bool), truth_hit, t_var, t_band, d_var[false], d_band[false], labels)
    ignored = det_hit & ~counts[np.maximum(det_truth, 0)] if tru else np.zeros(len(det), bool)
    return CylinderEvaluation(
        strict=strict, all=every,
        matches=tuple((det[i].id, tru[j].id) for i, j in pairs),
        missed=tuple(c.id for c, h in zip(tru, truth_hit) if not h),
        missed_strict=tuple(c.id for c, h, k in zip(tru, truth_hit, counts) if k and not h),
        false_ids=tuple(c.id for c, f in zip(det, false) if f),
        ignored_ids=tuple(c.id for c, g in zip(det, ignored) if g),
        not_counted=tuple(c.id for c, k in zip(tru, counts) if not k),
        n_detected=len(det), slicing_axes=axes, interval=float(interval), min_frames=int(min_frames))


# ---------------------------------------------------------------------- report
def _axis_name(a: tuple[float, float, float]) -> str:
    for name, v in (("x", (1.0, 0.0, 0.0)), ("y", (0.0, 1.0, 0.0)), ("z", (0.0, 0.0, 1.0))):
        if np.allclose(a, v):
            return name
        if np.allclose(a, [-c for c in v]):
            return "-" + name
    return "(" + ", ".join(f"{c:.3g}" for c in a) + ")"


def _ids(ids: tuple[int, ...], limit: int = 40) -> str:
    if not ids:
        return "none"
    text = ", ".join(map(str, ids[:limit]))
    return text + (f", ... ({len(ids)} in all)" if len(ids) > limit else "")


def format_report(evaluation: CylinderEvaluation) -> str:
    """A plain-text table of the evaluation: both scopes, their breakdowns and the id lists."""
    ev = evaluation
    axes = ", ".join(_axis_name(a) for a in ev.slicing_axes)

    def fmt(v: float) -> str:
        return "    -" if math.isnan(v) else f"{v:5.3f}"

    lines = [f"cylinders: {ev.n_detected} detected, {ev.all.total.n_truth} truth, "
             f"{ev.strict.total.n_truth} crossing >= {ev.min_frames} frames of {ev.interval:g} m along {axes}",
             f"{'':22s}{'N_T':>6s}{'N_R':>6s}{'N_F':>6s}{'recall':>8s}{'error':>8s}{'precision':>11s}"]
    for title, b in (("strict", ev.strict), ("all", ev.all)):
        rows = [(title, b.total)]
        rows += [(f"  {k}", r) for k, r in b.by_orientation.items()]
        rows += [(f"  r {k} m", r) for k, r in b.by_radius.items()]
        for name, r in rows:
            lines.append(f"{name:22s}{r.n_truth:6d}{r.n_recognised:6d}{r.n_false:6d}{fmt(r.recall):>8s}"
                         f"{fmt(r.error):>8s}{fmt(r.precision):>11s}")
    strict_missed = set(ev.missed_strict)
    lines += [f"missed (strict): {_ids(ev.missed_strict)}",
              f"missed (under {ev.min_frames} frames): {_ids(tuple(i for i in ev.missed if i not in strict_missed))}",
              f"false detections: {_ids(ev.false_ids)}",
              f"ignored in strict (matched a truth under {ev.min_frames} frames): {_ids(ev.ignored_ids)}"]
    return "\n".join(lines)


# ---------------------------------------------------------------------- files
def evaluate_files(cylinders_path: str | Path, truth_path: str | Path, *, slicing_axes: Sequence[Any] = _Z,
                   interval: float = 0.1, min_frames: int = 4) -> CylinderEvaluation:
    """:func:`evaluate_cylinders` of a ``cylinders.json``/``.csv`` (or a detection folder ``OUT/``)
    against a ``scene.json`` or truth ``cylinders.json`` (or a folder holding one).

    Raises
    ------
    CylinderFileError
        A file is missing or malformed.
    ParameterError
        A bad axis, interval or frame count.
    """
    detected = read_cylinders(cylinders_path)
    truth = read_truth_cylinders(truth_path)
    return evaluate_cylinders(detected, truth, slicing_axes=slicing_axes, interval=interval,
                              min_frames=min_frames)
