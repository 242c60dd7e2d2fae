"""How good proposals are: recall of the counting ground truth and false proposals per frame.

Matching follows the detection benchmarks (PASCAL VOC): proposals are taken best score first, each
claims the unclaimed gt box it overlaps most if that IoU is >= 0.5; a proposal that claims a gt box
of flag 0 (too small to count) is neither a hit nor false, one that claims nothing is false (a
second proposal on an already claimed box is a duplicate and false). Because the matching is greedy
in score order, the matching at a higher score threshold is the matching at the lowest one cut at
that threshold, so one matching gives the whole precision-recall curve.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slicetrack.errors import SequenceError
from slicetrack.geometry.boxes import iou_matrix

__all__ = ["FrameTruth", "FrameMatch", "match_frame", "ProposalEvaluation", "evaluate", "RADIUS_BANDS",
           "find_scene", "sequence_truth", "evaluate_sequence", "plot_curve"]

#: radius bands of the report, metres: [lo, hi)
RADIUS_BANDS = ((0.0, 0.03), (0.03, 0.1), (0.1, 0.3), (0.3, np.inf))


@dataclass(frozen=True, eq=False)
class FrameTruth:
    """Ground truth of one slice.

    Attributes
    ----------
    boxes : (k, 4) float64
        MOT boxes.
    flags : (k,) int
        1 counts, 0 too small to count.
    variant : (k,) bool
    radius : (k,) float64
        Radius of each box's cylinder, m (NaN when unknown).
    """

    boxes: np.ndarray
    flags: np.ndarray
    variant: np.ndarray
    radius: np.ndarray = field(default=None)

    def __post_init__(self) -> None:
        if self.radius is None:
            object.__setattr__(self, "radius", np.full(len(self.boxes), np.nan))


@dataclass(frozen=True, eq=False)
class FrameMatch:
    """The matching of one slice's proposals.

    Attributes
    ----------
    hit_score : (k,) float64
        Score of the proposal that claimed each gt box (-inf: none).
    kind : (n,) int8
        Per proposal: 1 hit, 0 false, -1 claimed a box that does not count.
    scores : (n,) float64
    """

    hit_score: np.ndarray
    kind: np.ndarray
    scores: np.ndarray


def match_frame(truth: FrameTruth, boxes: np.ndarray, scores: np.ndarray, *, iou: float = 0.5) -> FrameMatch:
    """Greedy one-to-one matching of a slice's proposals (best score first) to its gt boxes."""
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    scores = np.asarray(scores, float).ravel()
    k, n = len(truth.boxes), len(boxes)
    hit = np.full(k, -np.inf)
    kind = np.zeros(n, np.int8)
    if k and n:
        ov = iou_matrix(boxes, truth.boxes)
        free = np.ones(k, bool)
        for d in np.argsort(-scores, kind="stable"):
            cand = np.where(free, ov[d], -1.0)
            g = int(cand.argmax())
            if cand[g] >= iou:
                free[g] = False
                if truth.flags[g] == 1:
                    hit[g] = scores[d]
                    kind[d] = 1
                else:
                    kind[d] = -1
    return FrameMatch(hit, kind, scores)


@dataclass(frozen=True, eq=False)
class ProposalEvaluation:
    """Figures of a set of matched slices at every score threshold.

    Build with :func:`evaluate`; ask :meth:`at` for one threshold and :meth:`curve` for all.
    """

    hit_score: np.ndarray      # (G,) over every counting gt box
    variant: np.ndarray        # (G,) bool
    radius: np.ndarray         # (G,)
    false_scores: np.ndarray   # (F,) scores of false proposals
    hit_scores_all: np.ndarray  # (H,) scores of hits
    frames: int

    def threshold_for(self, max_false_per_frame: float) -> float:
        """The lowest threshold with at most ``max_false_per_frame`` false proposals per frame."""
        allowed = int(np.floor(max_false_per_frame * self.frames))
        f = np.sort(self.false_scores)[::-1]
        if len(f) <= allowed:
            return -np.inf
        # keep the `allowed` best false proposals at most: cut just above the next one
        return float(np.nextafter(f[allowed], np.inf))

    def at(self, threshold: float = -np.inf, *, min_radius: float = 0.0) -> dict:
        """Recall (all, invariant, variant, per radius band), false per frame and precision."""
        hit = np.isfinite(self.hit_score) & (self.hit_score >= threshold)     # a miss is -inf
        sel = ~(self.radius < min_radius)          # unknown radius counts
        rec = lambda m: (round(float(hit[m].mean()), 4) if m.any() else None)  # noqa: E731
        n_false = int((self.false_scores >= threshold).sum())
        n_hit = int((self.hit_scores_all >= threshold).sum())
        bands = {}
        for lo, hi in RADIUS_BANDS:
            m = (self.radius >= lo) & (self.radius < hi)
            bands[f"{lo:g}-{hi:g}"] = {"gt": int(m.sum()), "recall": rec(m)}
        return {"threshold": float(threshold), "gt": int(sel.sum()), "recall": rec(sel),
                "recall_invariant": rec(sel & ~self.variant), "recall_variant": rec(sel & self.variant),
                "gt_invariant": int((sel & ~self.variant).sum()), "gt_variant": int((sel & self.variant).sum()),
                "false_per_frame": round(n_false / max(self.frames, 1), 3),
                "precision": round(n_hit / (n_hit + n_false), 4) if n_hit + n_false else None,
                "frames": self.frames, "radius_bands": bands}

    def curve(self, *, min_radius: float = 0.0) -> dict[str, np.ndarray]:
        """Recall, precision and false proposals per frame at every distinct score (descending)."""
        sel = ~(self.radius < min_radius)
        hits = np.sort(self.hit_score[sel & np.isfinite(self.hit_score)])[::-1]
        t = np.unique(np.r_[self.hit_scores_all, self.false_scores])[::-1]
        if not len(t):
            return {k: np.zeros(0) for k in ("threshold", "recall", "precision", "false_per_frame")}
        n_hit_sel = np.searchsorted(-hits, -t, side="right")
        n_hit = np.searchsorted(-np.sort(self.hit_scores_all)[::-1], -t, side="right")
        n_false = np.searchsorted(-np.sort(self.false_scores)[::-1], -t, side="right")
        return {"threshold": t, "recall": n_hit_sel / max(int(sel.sum()), 1),
                "precision": n_hit / np.maximum(n_hit + n_false, 1),
                "false_per_frame": n_false / max(self.frames, 1)}


def evaluate(matches: list[tuple[FrameTruth, FrameMatch]]) -> ProposalEvaluation:
    """Pool the matchings of many slices."""
    hs, var, rad, fs, hits = [], [], [], [], []
    for truth, m in matches:
        c = truth.flags == 1
        hs.append(m.hit_score[c])
        var.append(np.asarray(truth.variant, bool)[c])
        rad.append(np.asarray(truth.radius, float)[c])
        fs.append(m.scores[m.kind == 0])
        hits.append(m.scores[m.kind == 1])
    cat = lambda v, dt=float: np.concatenate(v).astype(dt) if v else np.zeros(0, dt)  # noqa: E731
    return ProposalEvaluation(cat(hs), cat(var, bool), cat(rad), cat(fs), cat(hits), len(matches))


def find_scene(folder, scene: str | Path | None = None) -> Path | None:
    """The ``scene.json`` of a synthetic sequence: the one named, else the one beside the cloud the
    sequence was sliced from (None when there is none)."""
    if scene is not None:
        p = Path(scene)
        p = p / "scene.json" if p.is_dir() else p
        if not p.exists():
            raise SequenceError(f"{p}: no such scene file")
        return p
    src = folder.slices_json().get("source", {}).get("path")
    if src:
        p = Path(src).parent / "scene.json"
        if p.exists():
            return p
    return None


def sequence_truth(folder, *, scene: str | Path | None = None) -> dict[int, FrameTruth]:
    """Per frame the gt boxes, flags, orientation and (with a scene) radius of a sequence folder."""
    if not folder.has_gt():
        raise SequenceError(f"{folder.path}: no gt/gt.txt to evaluate against")
    gt = folder.read_gt()
    tracks = {t.id: t for t in folder.read_tracks()} if (folder.path / "gt" / "tracks.csv").exists() else {}
    radius_of: dict[int, float] = {}
    path = find_scene(folder, scene)
    if path is not None:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            radius_of = {int(c["id"]): float(c["radius"]) for c in doc["cylinders"]}
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SequenceError(f"{path}: not a scene file ({exc})") from None
    out = {}
    for f in np.unique(gt.frame):
        rows = gt.in_frame(int(f))
        ids = [int(i) for i in rows.ids]
        variant = np.array([getattr(tracks.get(i), "orientation", None) == "variant" for i in ids], bool)
        cyl = [getattr(tracks.get(i), "cylinder_id", None) for i in ids]
        radius = np.array([radius_of.get(int(c), np.nan) if c not in (None, "") else np.nan for c in cyl])
        out[int(f)] = FrameTruth(rows.boxes, rows.column("flag").astype(int), variant, radius)
    return out


def evaluate_sequence(truth: dict[int, FrameTruth], proposals, frames: list[int] | None = None) -> ProposalEvaluation:
    """Match a sequence's proposals (``Proposals`` rows) frame by frame; frames without gt count
    with an empty truth."""
    frames = sorted(set(truth) | set(int(f) for f in proposals.frame)) if frames is None else frames
    order = np.argsort(proposals.frame, kind="stable")
    fr = proposals.frame[order]
    starts = np.searchsorted(fr, frames, side="left")
    ends = np.searchsorted(fr, frames, side="right")
    empty = FrameTruth(np.zeros((0, 4)), np.zeros(0, int), np.zeros(0, bool))
    matches = []
    for f, a, b in zip(frames, starts, ends):
        t = truth.get(int(f), empty)
        idx = order[a:b]
        matches.append((t, match_frame(t, proposals.boxes[idx], proposals.scores[idx])))
    return evaluate(matches)


def plot_curve(evaluation: ProposalEvaluation, path: str | Path, *, threshold: float | None = None,
               title: str = "", min_radius: float = 0.03) -> Path:
    """A PNG of recall against false proposals per frame and of precision against recall."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), dpi=110)
    for label, mr in (("all radii", 0.0), (f"r >= {min_radius:g} m", min_radius)):
        c = evaluation.curve(min_radius=mr)
        axes[0].plot(c["false_per_frame"], c["recall"], label=label)
        axes[1].plot(c["recall"], c["precision"], label=label)
    if threshold is not None:
        at = evaluation.at(threshold, min_radius=min_radius)
        if at["recall"] is not None:
            axes[0].plot([at["false_per_frame"]], [at["recall"]], "o", color="k",
                         label=f"model threshold {threshold:.3f}")
            if at["precision"] is not None:
                axes[1].plot([at["recall"]], [at["precision"]], "o", color="k")
    axes[0].axhline(0.97, color="grey", lw=0.8, ls="--")
    axes[0].axvline(2.0, color="grey", lw=0.8, ls="--")
    axes[0].set_xscale("symlog", linthresh=1)
    axes[0].set_xlim(left=0)
    axes[0].set_xlabel("false proposals per frame")
    axes[0].set_ylabel("recall (IoU >= 0.5)")
    axes[1].set_xlabel("recall")
    axes[1].set_ylabel("precision")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 1.02)
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(title or "proposals")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
