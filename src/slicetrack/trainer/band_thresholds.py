"""Per size band thresholds of the last cascade stage, for the most hits at a budget of false ones.

One threshold on the verifier's probability spends the false proposals the model may make where
they buy the fewest ingredients: a thin pipe's ring of a few pixels and a vessel's ring of hundreds
score differently for the same evidence. :func:`band_thresholds` gives each size band its own
threshold so that together they keep the most held-back ingredients with at most the allowed false
proposals in all: the thresholds of equal marginal precision, found exactly by dynamic programming
over how many of the false proposals each band may keep.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from slicetrack.detection.cascade import Thresholds
from slicetrack.errors import ParameterError
from slicetrack.evaluation.proposals import FrameTruth, evaluate, match_frame

__all__ = ["band_thresholds", "BandAllocation", "calibrate_bands"]


@dataclass(frozen=True)
class BandAllocation:
    """The result of :func:`band_thresholds`.

    Attributes
    ----------
    thresholds : (B,) float64
        Per band, the lowest score a proposal needs.
    hits, false : (B,) int64
        Per band, the held-back hits and false proposals at or above its threshold.
    """

    thresholds: np.ndarray
    hits: np.ndarray
    false: np.ndarray


def _band_curve(hits: np.ndarray, false: np.ndarray, allowed: int, floor: float, ceiling: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """(allowed + 1,) thresholds and hit counts of one band when it may keep k = 0..allowed false
    proposals: the threshold just above its (k+1)-th best false one (never under ``floor`` nor over
    ``ceiling``)."""
    f = np.sort(np.asarray(false, float))[::-1]
    h = np.sort(np.asarray(hits, float))[::-1]
    k = np.arange(allowed + 1)
    t = np.full(allowed + 1, floor)
    inside = k < len(f)
    t[inside] = np.nextafter(f[k[inside]], np.inf)
    t = np.clip(t, floor, ceiling)
    kept = np.searchsorted(-h, -t, side="right")      # hits with a score >= t
    return t, kept


def band_thresholds(hits: list[np.ndarray], false: list[np.ndarray], allowed: int, *,
                    floor: float = 0.0, ceiling: float = 1.0) -> BandAllocation:
    """Per band thresholds keeping the most hits with at most ``allowed`` false proposals in all.

    Parameters
    ----------
    hits, false : list of (n_b,) arrays, one per band
        Scores of the held-back proposals of each band that hit a counting ingredient, and of those
        that hit none.
    allowed : int
        False proposals all bands together may keep.
    floor, ceiling : float
        No threshold is set below ``floor`` nor above ``ceiling`` (a band with no false proposal to
        spend on takes ``floor``).

    Returns
    -------
    BandAllocation
        Ties (equal hits) go to the allocation with fewer false proposals, then to keeping them in
        the earlier bands.
    """
    if len(hits) != len(false) or not len(hits):
        raise ParameterError("give the hit and false scores of the same bands, at least one")
    if allowed < 0:
        raise ParameterError(f"allowed false proposals must be >= 0, not {allowed}")
    if not floor <= ceiling:
        raise ParameterError(f"floor {floor} above ceiling {ceiling}")
    curves = [_band_curve(h, f, allowed, floor, ceiling) for h, f in zip(hits, false)]
    B, A = len(curves), allowed + 1
    # best[b][a]: most hits of bands 0..b with a false proposals spent in all (exactly a, at most
    # the band's own false count each: spending more than a band has changes nothing)
    n_false = [min(len(np.asarray(f)), allowed) for f in false]
    best = np.full((B, A), -1, np.int64)
    pick = np.zeros((B, A), np.int64)
    for a in range(n_false[0] + 1):
        best[0, a] = curves[0][1][a]
        pick[0, a] = a
    for b in range(1, B):
        kept = curves[b][1]
        for a in range(A):
            ks = np.arange(min(a, n_false[b]) + 1)
            prev = best[b - 1, a - ks]
            vals = np.where(prev >= 0, prev + kept[ks], -1)
            k = int(np.argmax(vals))                       # the first best: the fewest spent here
            best[b, a], pick[b, a] = vals[k], k
    total = best[B - 1]
    a = int(np.flatnonzero(total == total.max())[0])          # fewest false for the most hits
    ks = np.zeros(B, np.int64)
    for b in range(B - 1, -1, -1):
        ks[b] = pick[b, a]
        a -= ks[b]
    t = np.array([curves[b][0][ks[b]] for b in range(B)])
    kept_hits = np.array([curves[b][1][ks[b]] for b in range(B)])
    kept_false = np.array([int((np.asarray(false[b], float) >= t[b]).sum()) for b in range(B)])
    return BandAllocation(t, kept_hits, kept_false)


def calibrate_bands(detector, held: list, max_false_per_frame: float, edges: tuple[float, ...], *,
                    floor: float = 0.5) -> tuple[Thresholds, dict]:
    """The thresholds of ``detector`` with a verifier threshold per size band, calibrated on the
    held-back slices for the most hits at ``max_false_per_frame`` false proposals per frame.

    The held-back proposals are scored once with the verifier's plain probability (the cut at 0,
    bands recorded), matched to their gt, and :func:`band_thresholds` splits the false proposals
    allowed in all between the bands. The one cut, ``verifier``, stays where a single threshold
    would have put it; each band's threshold is mapped onto it.

    Parameters
    ----------
    detector : CascadeDetector
        With its verifier fitted.
    held : list of (image (H, W) uint8 or a callable reading it, (boxes, flags, variant))
    max_false_per_frame : float
    edges : increasing floats, px
        Band edges on the window's longest side.
    floor : float
        No band's threshold goes below this probability.

    Returns
    -------
    (Thresholds, dict)
        The detector's thresholds with ``bands`` and ``verifier_bands`` set, and the calibration's
        figures (per band: threshold, hits and false proposals kept, and the hits one threshold
        would keep at the same budget).
    """
    if detector.verifier is None:
        raise ParameterError("per band thresholds are the verifier's: the cascade has none")
    plain = replace(detector.thresholds, bands=tuple(edges),
                    verifier_bands=(detector.thresholds.verifier,) * (len(edges) + 1))   # identity map
    probe = detector.with_thresholds(plain)
    nb = len(edges) + 1
    hits, false = [[] for _ in range(nb)], [[] for _ in range(nb)]
    matches = []
    for image, (boxes, flags, variant) in held:
        det = probe.detect(image() if callable(image) else image, ferns_floor=0.0)
        truth = FrameTruth(boxes, flags, variant)
        m = match_frame(truth, det.boxes, det.scores)
        matches.append((truth, m))
        for b in range(nb):
            hits[b].append(det.scores[(m.kind == 1) & (det.bands == b)])
            false[b].append(det.scores[(m.kind == 0) & (det.bands == b)])
    hits = [np.concatenate(h) for h in hits]
    false = [np.concatenate(f) for f in false]
    allowed = int(np.floor(max_false_per_frame * max(len(held), 1)))
    single = max(0.0, evaluate(matches).threshold_for(max_false_per_frame))
    al = band_thresholds(hits, false, allowed, floor=min(floor, single))
    thresholds = replace(detector.thresholds, verifier=single, bands=tuple(edges),
                         verifier_bands=tuple(float(t) for t in al.thresholds))
    figures = {"edges": list(edges), "allowed_false": allowed, "single_threshold": single,
               "thresholds": [float(t) for t in al.thresholds],
               "hits": al.hits.tolist(), "false": al.false.tolist(),
               "single_hits": [int((h >= single).sum()) for h in hits],
               "single_false": [int((f >= single).sum()) for f in false]}
    return thresholds, figures
