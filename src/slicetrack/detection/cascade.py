"""The ingredient detector: scanning windows through the cascade of paper 5.2.2, then NMS.

Stages, cheapest first: the share of occupied pixels (TLD's variance test, for slices), the root
filter of the part-based model (DPM's own cascade rejects on it before placing parts), the full
part-based score ``s_d`` (eq. 1-2), the fern ensemble's mean posterior ``s_e`` (eq. 3), and ours,
the verifier: boosted trees on what lies around the window and the earlier stages' evidence, whose
probability is the proposal's score (the faithful version has no verifier and is scored by the
ferns). Survivors are suppressed by NMS and labelled invariant or variant by a logistic classifier
on their root features and shape. Beside the windows, ours again: strips found as lines
(:mod:`~slicetrack.detection.strips`) with their own classifier join the proposals, labelled variant,
before a last NMS. Features are computed a tile of windows at a time from integrals
kept at the lines those windows read (:mod:`~slicetrack.detection.tiles`), so memory is bounded by
a tile, not by the region or the slice.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slicetrack.detection.context import context_features, n_context
from slicetrack.detection.ferns import FernEnsemble
from slicetrack.detection.hog import CHANNELS, channels
from slicetrack.detection.memory_gate import MemoryGate, region_working_set, strip_working_set
from slicetrack.detection.parts import PartModel
from slicetrack.detection.rings import RingStage
from slicetrack.detection.score_maps import band_edges, onto_threshold, size_bands
from slicetrack.detection.shape import extend_arcs
from slicetrack.detection.strips import StripStage
from slicetrack.detection.tiles import tiles_of
from slicetrack.detection.trees import BoostedTrees
from slicetrack.detection.windows import WindowParams, occupancy_integral, occupied_windows, region_windows, \
    windows_of_keys
from slicetrack.errors import ParameterError
from slicetrack.geometry.boxes import iou_matrix, nms, suppress_contained

__all__ = ["Thresholds", "Detections", "CascadeDetector", "orientation_features", "verifier_features"]


@dataclass(frozen=True)
class Thresholds:
    """Stage thresholds (calibrated on held-back data by the trainer and stored in the model).

    The first, cheapest stages are look-ups in an integral image of the occupied pixels: the share
    of occupied pixels within the range the training ingredients had (TLD's patch-variance test, for
    slices), and, when ``edge_support`` is 1, an occupied pixel near each of the four sides (an
    ingredient's box is the extent of its points; the faithful version sets it to 0). ``strips`` is
    the strip classifier's probability a strip needs (see :meth:`CascadeDetector.strip_scores`).

    ``bands`` and ``verifier_bands`` give the verifier a threshold per size band of window (edges
    in px of its longest side; one more threshold than edges; empty: ``verifier`` for every
    window). Each band's probability is mapped onto ``verifier``
    (:func:`~slicetrack.detection.score_maps.onto_threshold`), which stays the one cut.

    ``contained`` (0: off, models before it) drops, after the last NMS, a proposal with at least
    that share of its box inside a larger (1.2x the area), better-scoring one
    (:func:`~slicetrack.geometry.boxes.suppress_contained`): one side line of a wide pipe's strip,
    or an arc of a ring, inside the proposal of the whole ingredient, whose IoU with it is too low
    for NMS.
    """

    occupancy_min: float = 0.0
    occupancy_max: float = 1.0
    edge_support: float = 1.0
    root: float = -np.inf
    parts: float = 0.0
    ferns: float = 0.5
    nms_iou: float = 0.4
    orientation: float = 0.5
    verifier: float = 0.5
    strips: float = 0.5
    bands: tuple[float, ...] = ()
    verifier_bands: tuple[float, ...] = ()
    contained: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.contained <= 1:
            raise ParameterError(f"contained is a share of a box, in [0, 1] (0: off), not {self.contained}")
        object.__setattr__(self, "bands", band_edges(self.bands))
        object.__setattr__(self, "verifier_bands", tuple(float(v) for v in self.verifier_bands))
        if (self.bands or self.verifier_bands) and len(self.verifier_bands) != len(self.bands) + 1:
            raise ParameterError(f"{len(self.bands)} band edges need {len(self.bands) + 1} verifier "
                                 f"thresholds, not {len(self.verifier_bands)}")


@dataclass(frozen=True, eq=False)
class Detections:
    """Proposals of one slice.

    Attributes
    ----------
    boxes : (n, 4) float64
        MOT boxes.
    scores : (n,) float64
        Fern posterior (0..1) of each proposal.
    orientation : tuple of str
    stages : dict of str to int
        Windows entering each stage and surviving it.
    bands : (n,) int64
        Size band (:attr:`Thresholds.bands`) of the window each proposal came from; -1 for a strip,
        -2 for a ring.
    """

    boxes: np.ndarray
    scores: np.ndarray
    orientation: tuple[str, ...]
    part_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stages: dict = field(default_factory=dict)
    bands: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def verifier_features(context: np.ndarray, parts: np.ndarray, ferns: np.ndarray, root: np.ndarray,
                      patches: np.ndarray) -> np.ndarray:
    """(n, d) rows of the verifier: context features, part score, fern posterior, root grid, fern patch."""
    n = len(parts)
    return np.concatenate([context, np.asarray(parts, float)[:, None], np.asarray(ferns, float)[:, None],
                           np.asarray(root).reshape(n, -1), np.asarray(patches).reshape(n, -1)], axis=1)


def orientation_features(root: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Features of the orientation classifier: the root grid, log aspect and log size."""
    w = np.asarray(windows, float)
    shape = np.stack([np.log(w[:, 2] / w[:, 3]), np.log(np.sqrt(w[:, 2] * w[:, 3]))], axis=1)
    return np.concatenate([root.reshape(len(w), -1), shape], axis=1)


#: the gate of a detector scoring on its own (no budget: every region at once)
_NO_GATE = MemoryGate(None)


class CascadeDetector:
    """Proposals by the cascade of 5.2.2.

    Parameters
    ----------
    parts : PartModel
    ferns : FernEnsemble
    orientation : (d + 1,) float64
        Logistic weights (last: bias) of P(variant | features).
    thresholds : Thresholds
    windows : WindowParams
    verifier : BoostedTrees, optional
        Ours, after the paper's stages: boosted trees on what lies around the window (context
        features), the part and fern scores, the root grid and the fern patch. Its probability is
        the proposal's score. None in the faithful version, whose score is the fern posterior.
    profiles : bool
        Whether the verifier's context features include the occupancy profiles along and across
        the window (models trained before they existed do not).
    extend : bool
        Ours, after NMS: grow each proposal that holds a circle arc to every occupied pixel on its
        circle (:func:`~slicetrack.detection.shape.extend_arcs`; a gt box is the extent of all its
        cylinder's points, a large vessel's sparse far side included), then suppress again. Off in
        the faithful version and in models trained before it existed.
    strips : StripStage, optional
        Ours, beside the windows: strips found as lines (:mod:`~slicetrack.detection.strips`),
        scored by their own classifier and cut at ``thresholds.strips`` (see :meth:`strip_scores`
        for the scale their proposal scores share with the cascade's); they join the cascade's
        proposals before a last NMS, labelled variant. None in the faithful version and in models
        trained before it existed.
    rings : RingStage, optional
        Ours, beside the windows and the strips: the rings of large upright cylinders found by their
        geometry (:mod:`~slicetrack.detection.rings`; the windows miss the largest and the noisiest),
        scored just above the final threshold by their quality (see :meth:`ring_scores`) and
        joining the proposals before one more NMS, labelled invariant. Nothing in it is learned.
        None in the faithful version and in models made before it existed.
    """

    def __init__(self, parts: PartModel, ferns: FernEnsemble, orientation: np.ndarray, *,
                 thresholds: Thresholds | None = None, windows: WindowParams | None = None,
                 verifier: BoostedTrees | None = None, profiles: bool = True, extend: bool = False,
                 strips: StripStage | None = None, rings: RingStage | None = None) -> None:
        self.parts = parts
        self.strips = strips
        self.rings = rings
        self.ferns = ferns
        self.verifier = verifier
        self.profiles = profiles
        self.extend = extend
        self.orientation = np.asarray(orientation, float)
        self.thresholds = thresholds or Thresholds()
        self.windows = windows or WindowParams()

    #: windows whose features are computed at once (bounds the memory of a large region)
    CHUNK = 4096
    #: windows whose part grids are made and filtered at once (they stay in the cache)
    FINE_BLOCK = 512

    def score_windows(self, image: np.ndarray, *, keep_all: bool = False, near: np.ndarray | None = None,
                      features: bool = False, compact: bool = False, gate: MemoryGate | None = None) -> dict:
        """The stage scores of every window, or with ``compact`` of those a decision reads (for
        calibration, the stage table and :meth:`decide`).

        Parameters
        ----------
        image : (h, w) uint8
        keep_all : bool
            Score every stage of every window, ignoring the thresholds.
        near : (k, 4), optional
            Only windows overlapping one of these boxes by IoU >= 0.5 (calibration around the gt).

        features : bool
            Also return ``features``: the verifier's feature rows of the windows that reach it (those
            passing the fern threshold), and ``reached`` (n,) bool, which those are.
        compact : bool
            Keep only the windows that pass the part stage, all that :meth:`decide` reads (the others
            have no fern score), and count the rest in ``counts`` (``edges``, ``root``): a pipe-rack
            slice places half a million windows, and their scores would otherwise be held until the
            slice is decided. Not with ``keep_all`` or ``features``.
        gate : MemoryGate, optional
            Shared by threads scoring other slices: each region is scored once its estimated
            working set (:func:`~slicetrack.detection.memory_gate.region_working_set`) fits beside
            theirs.

        Returns
        -------
        dict with ``windows`` (n, 4), ``root``, ``parts``, ``ferns``, ``verifier`` (n,) scores (NaN
        where a stage did not run because an earlier one rejected), ``variant`` (n,) P(variant) (of the
        windows that reached the verifier, NaN elsewhere; of all with ``keep_all`` or no verifier), and
        ``image``, the slice itself (what :meth:`decide` grows arcs on).
        """
        if compact and (keep_all or features):
            raise ParameterError("compact scores keep only the windows a decision reads: "
                                 "not with keep_all or features")
        img = np.asarray(image)
        t = self.thresholds
        counts = {"edges": 0, "root": 0}
        outs = {k: [] for k in ("windows", "root", "parts", "ferns", "verifier", "variant", "reached")}
        feats_out = []
        verify = self.verifier is not None or features
        occ = occupancy_integral(img)
        scanned = occupied = 0
        stats: dict = {}
        # each region's windows as packed keys (8 bytes a window; a rack region holds millions), made
        # into boxes a tile at a time
        for (x0, y0, x1, y1), keys in region_windows(img, self.windows, stats=stats, keys=True, occupancy=occ):
            scanned += len(keys)
            if not keep_all:
                edges = t.edge_support >= 0.5 and not self.windows.snap     # snapped windows touch all sides
                level = occupied_windows(occ, keys, share=(t.occupancy_min, t.occupancy_max), edges=edges)
                occupied += int(np.count_nonzero(level))
                keys = keys[level == (2 if edges else 1)]
                del level
                if not len(keys):
                    continue
            if near is not None:
                if not len(near):
                    continue
                keys = keys[iou_matrix(windows_of_keys(keys), near).max(axis=1) >= 0.5]
                if not len(keys):
                    continue
            with (gate or _NO_GATE).hold(region_working_set((y1 - y0, x1 - x0), len(keys))):
                self._score_region(img[y0:y1, x0:x1], keys, (x0, y0), occ, outs, feats_out, counts, keep_all=keep_all,
                                   verify=verify, features=features, compact=compact)
            del keys                                   # before the next region's are made
        extra = {"scanned": scanned, "occupied": occupied, "placed": stats.get("placed", scanned), "image": img,
                 "occupancy": occ}
        if compact:
            extra["counts"] = counts
        if features:
            extra["features"] = np.concatenate(feats_out) if feats_out else np.zeros((0, self.n_verifier_features))
        if not outs["windows"]:
            return {"windows": np.zeros((0, 4)), "reached": np.zeros(0, bool), **extra,
                    **{k: np.zeros(0) for k in ("root", "parts", "ferns", "verifier", "variant")}}
        return {**{k: np.concatenate(v) for k, v in outs.items()}, **extra}

    def _score_region(self, crop: np.ndarray, keys: np.ndarray, offset: tuple[int, int], occ: np.ndarray,
                      outs: dict, feats_out: list, counts: dict, *, keep_all: bool, verify: bool, features: bool,
                      compact: bool) -> None:
        """Score one region's windows (keys) on its crop, from ``offset`` = (x0, y0) in the slice,
        appending to ``outs`` and ``feats_out`` and adding to ``counts`` (:meth:`score_windows`)."""
        t = self.thresholds
        L = self.parts.layout
        x0, y0 = offset
        ch = channels(crop)
        # tile by tile, keeping with ``compact`` only what a decision reads: a rack region holds
        # millions of windows, and their grown copies and five scores each were 120 MB and more
        got_idx, got_val, rows, rows_of = [], {k: [] for k in outs if k != "windows"}, [], []
        for index, tw, fw, tile in tiles_of(ch, keys, L, self.ferns.patch_size, offset=(x0, y0),
                                            context=self.windows.context):
            for c in range(0, len(index), self.CHUNK):
                ii = index[c:c + self.CHUNK]
                got, X = self._score_chunk(tile, tw[c:c + self.CHUNK], fw[c:c + self.CHUNK], occ,
                                           keep_all=keep_all, verify=verify)
                if features and X is not None:
                    rows.append(X)
                    rows_of.append(ii[got["reached"]])
                if compact:
                    counts["edges"] += len(ii)
                    counts["root"] += int((got["root"] >= t.root).sum())
                    kept = ~np.isnan(got["ferns"])
                    ii, got = ii[kept], {k: v[kept] for k, v in got.items()}
                got_idx.append(ii)
                for k, v in got.items():
                    got_val[k].append(v if k == "reached" else np.asarray(v, np.float64))
            del tile, tw, fw                            # before the next tile's integrals are made
        idx = np.concatenate(got_idx)
        order = np.argsort(idx, kind="stable")          # the region's own order of windows
        outs["windows"].append(windows_of_keys(keys[idx[order]]))
        for k, v in got_val.items():
            outs[k].append(np.concatenate(v)[order])
        if rows:                                   # the verifier's rows in the windows' order
            feats_out.append(np.concatenate(rows)[np.argsort(np.concatenate(rows_of), kind="stable")])

    def _score_chunk(self, tile, w: np.ndarray, fw: np.ndarray, occ: np.ndarray, *, keep_all: bool,
                     verify: bool) -> tuple[dict, np.ndarray | None]:
        """The stages on some windows of one tile, cheapest first, each on the survivors of the one
        before: ``({root, parts, ferns, verifier, variant, reached}, verifier rows or None)``."""
        t = self.thresholds
        root = tile.root(fw)
        rs = self.parts.root_scores(root)
        ps, fs, vs = (np.full(len(w), np.nan) for _ in range(3))
        reached = np.zeros(len(w), bool)
        X = None
        stage = np.ones(len(w), bool) if keep_all else rs >= t.root
        if stage.any():
            # a block of windows at a time: a block's part grids (10 KB a window) stay in the cache
            # between their making and the part filters reading them (4096 at once, 41 MB, took
            # twice as long to make)
            idx = np.flatnonzero(stage)
            for b in range(0, len(idx), self.FINE_BLOCK):
                ib = idx[b:b + self.FINE_BLOCK]
                ps[ib] = rs[ib] + self.parts.part_responses(tile.fine(fw[ib])).max(axis=2).sum(axis=1)
            stage2 = stage & ((ps >= t.parts) | keep_all)
            if stage2.any():
                patches = tile.patches(fw[stage2])
                fs[stage2] = self.ferns.predict_proba(patches)
                stage3 = stage2.copy()
                if not keep_all:
                    stage3[stage2] = fs[stage2] >= t.ferns
                if verify and stage3.any():
                    X = verifier_features(context_features(occ, w[stage3], profiles=self.profiles),
                                          ps[stage3], fs[stage3], root[stage3], patches[stage3[stage2]])
                    if self.verifier is not None:
                        vs[stage3] = self.verifier.predict_proba(X)
                    reached |= stage3
        # the orientation label is only read for proposals, all of which reached the verifier
        variant = np.full(len(w), np.nan)
        label = np.ones(len(w), bool) if keep_all or not verify else reached
        if label.any():
            z = orientation_features(root[label], w[label]) @ self.orientation[:-1] + self.orientation[-1]
            variant[label] = 1 / (1 + np.exp(-np.clip(z, -50, 50)))
        return {"root": rs, "parts": ps, "ferns": fs, "verifier": vs, "variant": variant, "reached": reached}, X

    @property
    def final_threshold(self) -> float:
        """The threshold on the proposal score: the verifier's, or the ferns' without one."""
        return self.thresholds.verifier if self.verifier is not None else self.thresholds.ferns

    @property
    def n_verifier_features(self) -> int:
        L = self.parts.layout
        return n_context(self.profiles) + 2 + L.root[0] * L.root[1] * CHANNELS + self.ferns.patch_size ** 2

    def detect(self, image: np.ndarray, *, ferns_floor: float | None = None) -> Detections:
        """Proposals of one slice image.

        ``ferns_floor`` lowers the fern threshold (never raises it): an evaluation that sweeps the
        threshold runs once at the floor and cuts the result (NMS is greedy in score order, so the
        proposals at a higher threshold are those at the floor with a score above it).
        """
        return self.decide(self.score_windows(image, compact=True), ferns_floor=ferns_floor)

    def detect_with_scores(self, image: np.ndarray, *, ferns_floor: float | None = None,
                           compact: bool = False, gate: MemoryGate | None = None) -> tuple[Detections, dict]:
        """:meth:`detect` and the stage scores it decided on (every scored window, for stage-by-stage
        evaluation; with ``compact`` only those :meth:`decide` reads); ``gate`` as
        :meth:`score_windows`'."""
        s = self.score_windows(image, compact=compact, gate=gate)
        return self.decide(s, ferns_floor=ferns_floor, gate=gate), s

    def score(self, s: dict) -> np.ndarray:
        """(n,) the proposal score of each scored window: the verifier's probability, or without a
        verifier the fern posterior with ties broken by the part score (-inf where not scored)."""
        if self.verifier is not None:
            p = np.nan_to_num(s["verifier"], nan=-np.inf)
            t = self.thresholds
            if not t.bands:
                return p
            band_t = np.asarray(t.verifier_bands)[size_bands(s["windows"], t.bands)]
            return onto_threshold(p, band_t, t.verifier)
        return np.nan_to_num(s["ferns"], nan=-np.inf) + 1e-3 / (1 + np.exp(-np.clip(np.nan_to_num(s["parts"]),
                                                                                     -50, 50)))

    def survivors(self, s: dict, *, ferns_floor: float | None = None) -> dict[str, np.ndarray]:
        """(n,) bool per stage: which of the scored windows pass every stage up to it. The last
        stage (the verifier, or the ferns without one) cuts the proposal score at its threshold,
        lowered to ``ferns_floor`` when that is given."""
        t = self.thresholds
        root = s["root"] >= t.root
        parts = root & (np.nan_to_num(s["parts"], nan=-np.inf) >= t.parts)
        cut = self.final_threshold if ferns_floor is None else min(self.final_threshold, ferns_floor)
        alive = {"edges": np.ones(len(s["windows"]), bool), "root": root, "parts": parts}
        if self.verifier is None:
            alive["ferns"] = parts & (self.score(s) >= cut)
        else:
            alive["ferns"] = parts & (np.nan_to_num(s["ferns"], nan=-np.inf) >= t.ferns)
            alive["verifier"] = alive["ferns"] & (self.score(s) >= cut)
        return alive

    def decide(self, s: dict, *, ferns_floor: float | None = None, gate: MemoryGate | None = None) -> Detections:
        """Proposals from the stage scores of :meth:`score_windows`; the strip stage runs under
        ``gate`` as :meth:`merge_strips`' does."""
        t = self.thresholds
        n = len(s["windows"])
        alive = self.survivors(s, ferns_floor=ferns_floor)
        score = self.score(s)
        pass_root, pass_parts, pass_ferns = alive["root"], alive["parts"], alive["ferns"]
        final = alive.get("verifier", pass_ferns)
        idx = np.flatnonzero(final)
        keep = idx[nms(s["windows"][idx], score[idx], threshold=t.nms_iou)] if len(idx) else idx
        boxes = s["windows"][keep]
        if self.extend and len(keep) and s.get("image") is not None:
            # grown boxes may now cover one another: suppress again (still greedy in score order, so
            # the proposals at a higher threshold stay those at a lower one with a higher score)
            boxes = extend_arcs(s["image"], boxes)[0]
            again = nms(boxes, score[keep], threshold=t.nms_iou)
            keep, boxes = keep[again], boxes[again]
        scores, part_scores = score[keep], s["parts"][keep]
        bands = size_bands(s["windows"][keep], t.bands)
        orient = tuple("variant" if v >= t.orientation else "invariant" for v in s["variant"][keep])
        extra_counts = {}
        if self.strips is not None and s.get("image") is not None:
            boxes, scores, part_scores, orient, bands, extra_counts = self.merge_strips(
                s["image"], boxes, scores, part_scores, orient, bands=bands, occupancy=s.get("occupancy"),
                cut=self.final_threshold if ferns_floor is None else min(self.final_threshold, ferns_floor), gate=gate)
        if self.rings is not None and s.get("image") is not None:
            boxes, scores, part_scores, orient, bands, ring_counts = self.merge_rings(
                s["image"], boxes, scores, part_scores, orient, bands=bands, occupancy=s.get("occupancy"))
            extra_counts.update(ring_counts)
        if t.contained > 0:
            boxes, scores, part_scores, orient, bands, held_counts = self.drop_contained(
                boxes, scores, part_scores, orient, bands)
            extra_counts.update(held_counts)
        counts = s.get("counts", {"edges": n, "root": int(pass_root.sum())})    # compact scores count apart
        stages = {"windows": int(s["scanned"]), "occupancy": int(s["occupied"]), "edges": counts["edges"],
                  "root": counts["root"], "parts": int(pass_parts.sum()),
                  "ferns": int(pass_ferns.sum()), **({"verifier": int(final.sum())} if self.verifier is not None
                                                      else {}), "nms": len(keep), **extra_counts}
        stages = {"placed": int(s.get("placed", s["scanned"])), **stages}
        return Detections(boxes, scores, orient, part_scores, stages, bands)

    def _with(self, **changes) -> "CascadeDetector":
        """A detector sharing every stage of this one but ``changes`` (constructor arguments)."""
        kw = dict(thresholds=self.thresholds, windows=self.windows, verifier=self.verifier,
                  profiles=self.profiles, extend=self.extend, strips=self.strips, rings=self.rings)
        kw.update(changes)
        return CascadeDetector(self.parts, self.ferns, self.orientation, **kw)

    def with_thresholds(self, thresholds: Thresholds) -> "CascadeDetector":
        """A detector of the same stages (shared) cut at ``thresholds``."""
        return self._with(thresholds=thresholds)

    def with_windows(self, windows: WindowParams) -> "CascadeDetector":
        """A detector of the same stages and thresholds (shared) that places ``windows``."""
        return self._with(windows=windows)

    def with_strips(self, strips: StripStage | None) -> "CascadeDetector":
        """A detector of the same cascade (stages and thresholds shared) with ``strips`` as its strip
        stage (None: the cascade alone)."""
        return self._with(strips=strips)

    def with_rings(self, rings: RingStage | None) -> "CascadeDetector":
        """A detector of the same cascade and strips with ``rings`` as its ring stage (None: none)."""
        return self._with(rings=rings)

    def strip_scores(self, probability: np.ndarray) -> np.ndarray:
        """(n,) proposal scores of strips of classifier ``probability`` (n,): a piecewise linear map
        of [0, 1] onto itself taking the strips' threshold to the cascade's final one, so one
        threshold cuts every proposal as each stage was calibrated, and a sweep of it (the
        precision-recall curve, ``ferns_floor``) moves both together."""
        return onto_threshold(probability, float(self.thresholds.strips), self.final_threshold)

    def merge_strips(self, image: np.ndarray, boxes: np.ndarray, scores: np.ndarray, part_scores: np.ndarray,
                     orient: tuple[str, ...], *, cut: float, bands: np.ndarray | None = None,
                     occupancy: np.ndarray | None = None, gate: MemoryGate | None = None):
        """The cascade's proposals (boxes (n, 4), scores, part scores and labels, best first) and the
        strips whose score (:meth:`strip_scores`) is at least ``cut``, suppressed together (best
        score first; a strip's part score is NaN, its band -1), with the strip counts of the stage
        table (``strips``: candidates, ``strips kept``: above the cut, ``proposals``: after the last
        NMS): ``(boxes, scores, part_scores, labels, bands, counts)``. ``occupancy`` is the slice's
        :func:`~slicetrack.detection.windows.occupancy_integral` when the caller has it. The strip
        stage holds ``gate`` (threads scoring other slices share it) for its estimated working set
        (:func:`~slicetrack.detection.memory_gate.strip_working_set`): a floor's slice held 127 MB
        there, beside another slice's region of as much (medium plant 12 at 3 % noise)."""
        occ = occupancy_integral(image) if occupancy is None else occupancy
        with (gate or _NO_GATE).hold(strip_working_set(np.shape(image), int(occ[-1, -1]))):
            sb, sp = self.strips.score(image, occ)
        ss = self.strip_scores(sp)
        up = ss >= cut
        counts = {"strips": int(len(up)), "strips kept": int(up.sum())}
        return self._suppress_with(boxes, scores, part_scores, orient, bands, sb[up], ss[up], "variant", -1, counts)

    def _suppress_with(self, boxes, scores, part_scores, orient, bands, extra_boxes, extra_scores, label: str,
                       band: int, counts: dict):
        """The proposals so far and ``extra`` boxes (strips or rings, labelled ``label``, of part score
        NaN and band ``band``) suppressed together, best score first; ``counts`` gets the number
        left as ``proposals``."""
        allb = np.concatenate([np.asarray(boxes, float).reshape(-1, 4), np.asarray(extra_boxes, float).reshape(-1, 4)])
        alls = np.concatenate([np.asarray(scores, float), extra_scores])
        keep = nms(allb, alls, threshold=self.thresholds.nms_iou) if len(allb) else np.zeros(0, np.int64)
        labels = tuple(orient) + (label,) * len(extra_scores)
        ps = np.concatenate([np.asarray(part_scores, float), np.full(len(extra_scores), np.nan)])
        bd = np.concatenate([np.zeros(len(scores), np.int64) if bands is None else np.asarray(bands, np.int64),
                             np.full(len(extra_scores), band, np.int64)])
        counts["proposals"] = int(len(keep))
        return allb[keep], alls[keep], ps[keep], tuple(labels[i] for i in keep), bd[keep], counts

    def drop_contained(self, boxes: np.ndarray, scores: np.ndarray, part_scores: np.ndarray,
                       orient: tuple[str, ...], bands: np.ndarray | None = None):
        """The proposals (boxes (n, 4), scores, part scores, labels and bands) without those held in
        better ones (``thresholds.contained``; best first), with the counts of the stage table
        (``merged``: before, ``proposals``: after): ``(boxes, scores, part_scores, labels, bands,
        counts)``."""
        boxes = np.asarray(boxes, float).reshape(-1, 4)
        keep = suppress_contained(boxes, scores, share=self.thresholds.contained)
        bd = np.zeros(len(boxes), np.int64) if bands is None else np.asarray(bands, np.int64)
        counts = {"merged": int(len(boxes)), "proposals": int(len(keep))}
        return (boxes[keep], np.asarray(scores, float)[keep], np.asarray(part_scores, float)[keep],
                tuple(orient[i] for i in keep), bd[keep], counts)

    def ring_scores(self, quality: np.ndarray) -> np.ndarray:
        """(n,) proposal scores of rings of ``quality`` (n,) in 0..1: from the final threshold up to
        half way to 1. A ring is kept at any threshold up to the final one (nothing in it was
        calibrated), and a window or strip the cascade scored higher wins the last NMS."""
        t = self.final_threshold
        return t + (1 - t) * 0.5 * np.clip(np.asarray(quality, float), 0, 1)

    def merge_rings(self, image: np.ndarray, boxes: np.ndarray, scores: np.ndarray, part_scores: np.ndarray,
                    orient: tuple[str, ...], *, bands: np.ndarray | None = None,
                    occupancy: np.ndarray | None = None):
        """The proposals so far (boxes (n, 4), scores, part scores, labels and bands, best first) and
        the rings of the slice, suppressed together (best score first; a ring's part score is NaN,
        its band -2), with the ring counts of the stage table (``rings``: found, ``proposals``:
        after this NMS): ``(boxes, scores, part_scores, labels, bands, counts)``. ``occupancy`` is the
        slice's :func:`~slicetrack.detection.windows.occupancy_integral` when the caller has it."""
        rb, quality = self.rings.find(image, occupancy=occupancy)
        return self._suppress_with(boxes, scores, part_scores, orient, bands, rb, self.ring_scores(quality),
                                   "invariant", -2, {"rings": int(len(rb))})
