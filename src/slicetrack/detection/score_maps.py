"""Maps of classifier probabilities onto the one proposal score that a single threshold cuts.

The cascade's proposals come from stages calibrated apart: the verifier per size band of window,
the strips by their own classifier. Each such stage's probability ``p`` is mapped piecewise linearly
onto [0, 1] so that its own threshold lands on the cascade's final one: the order within a stage is
kept, one threshold cuts every proposal as each was calibrated, and a sweep of that threshold (the
precision-recall curve, ``ferns_floor``) moves them all together.
"""

from __future__ import annotations

import numpy as np

from slicetrack.errors import ParameterError

__all__ = ["band_edges", "onto_threshold", "size_bands"]


def band_edges(edges) -> tuple[float, ...]:
    """``edges`` as a tuple of floats, checked: positive and increasing (px; empty: no bands)."""
    out = tuple(float(v) for v in edges)
    if any(b <= a for a, b in zip(out, out[1:])) or any(v <= 0 for v in out):
        raise ParameterError(f"band edges must be positive and increasing, not {out}")
    return out


def onto_threshold(p: np.ndarray, t_from: np.ndarray | float, t_to: float) -> np.ndarray:
    """(n,) ``p`` mapped piecewise linearly so that ``t_from`` goes to ``t_to``, 0 to 0 and 1 to 1.

    Parameters
    ----------
    p : (n,) float
        Probabilities in [0, 1] (-inf stays -inf: not scored).
    t_from : float or (n,) float
        The threshold each probability was calibrated at (one, or one per value).
    t_to : float
        The threshold they are to be cut at.
    """
    p = np.asarray(p, float)
    tf = np.broadcast_to(np.asarray(t_from, float), p.shape)
    tv = float(np.clip(t_to, 0.0, 1.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = np.where(tf > 0, p * (tv / tf), tv)
        hi = np.where(tf < 1, tv + (p - tf) * ((1 - tv) / (1 - tf)), 1.0)
    out = np.where(p < tf, lo, hi)
    return np.where(np.isneginf(p), -np.inf, out)


def size_bands(boxes: np.ndarray, edges: tuple[float, ...]) -> np.ndarray:
    """(n,) int64 band of each box by its longest side: 0 below ``edges[0]`` px, ..., ``len(edges)``
    at or above the last edge (all 0 without edges).

    Parameters
    ----------
    boxes : (n, 4) MOT boxes
    edges : increasing floats, px
    """
    b = np.asarray(boxes, float).reshape(-1, 4)
    if not len(edges):
        return np.zeros(len(b), np.int64)
    return np.searchsorted(np.asarray(edges, float), np.maximum(b[:, 2], b[:, 3]), side="right").astype(np.int64)
