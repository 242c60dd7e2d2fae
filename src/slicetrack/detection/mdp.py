"""Simultaneous multi-cylinder tracking with one MDP per cylinder (paper 5.1-5.5, 6, Algorithm 1).

Each cylinder's lifetime is an MDP with the states Positive, Online, Offline and Negative (Fig. 5):

* **Positive -> Online / Negative**: a proposal no Online ingredient covers starts an MDP; the
  Positive SVM (eq. 4) on its 6 values (:func:`~slicetrack.detection.mdp_features.positive_features`)
  accepts it as the start of a cylinder or drops it.
* **Online -> Online / Offline**: the template is followed by pyramidal LK (the
  :class:`~slicetrack.detection.template_tracker.TemplateTracker`); the rule of eq. 5 keeps it Online
  while the median forward-backward error is below ``e0`` and the mean change of the box area over
  the past K ingredients is below ``e1`` (invariant) or above ``e2`` (variant). We measure that
  change relative to the mean area (a 1 px jitter of a 100 px ring and of a 10 px ring are then
  alike); the paper leaves the unit open. A proposal that overlaps the tracked box (IoU >=
  ``snap_iou``, centred near it) gives the box its extent, as MDP_Tracking's tracked state leans on its detection.
* **Offline -> Online / Offline / Negative**: the 14 values of Table 1 between the ingredient and
  every proposal not covered by an Online ingredient (and inside the gate), the association SVM
  (eq. 6-7) and the Hungarian method (:func:`scipy.optimize.linear_sum_assignment`); an assigned
  ingredient is Online again with its template re-initialised from the proposal (5.3.2) and the
  frames in between filled by interpolation; Offline for more than ``T`` frames: Negative, the
  cylinder ends at the first Offline frame (backtracking, 5.5).

The tracker returns tracks (boxes per frame, orientation, states); the files of ``SEQ/results/``
are written by :func:`write_results`, the cylinders by :mod:`slicetrack.detection.recovery`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from slicetrack.datasets.mot import MotTable
from slicetrack.datasets.sidecars import Proposals, ResultTrack
from slicetrack.detection.mdp_features import (ASSOCIATION_DIM, POSITIVE_DIM, association_features,
                                               positive_features)
from slicetrack.detection.template_tracker import LKParams, TemplateTracker
from slicetrack.errors import ParameterError
from slicetrack.geometry.boxes import iou_matrix

__all__ = ["TrackerParams", "TrackerModel", "Track", "TrackingResult", "MDPTracker", "AssociationEvent",
           "area_change", "write_results"]

_BIG = 1e9


@dataclass(frozen=True)
class TrackerParams:
    """Thresholds of the MDP (the learned ones are set by the trainer and stored in the model).

    Parameters
    ----------
    e0 : float
        Online while the median FB error is below this, pixels (MDP_Tracking: 10).
    e1 : float
        Invariant ingredients stay Online while the mean relative area change is below this.
    e2 : float
        Variant ingredients stay Online while the mean relative area change is above this.
    T : int
        Offline for more than T frames: Negative.
    K : int
        Templates (and areas) kept from the past Online frames (MDP_Tracking: 10).
    cover_iou : float
        A proposal is covered by an Online ingredient at this IoU.
    snap_iou : float
        A tracked box takes the extent of a proposal it overlaps at this IoU and whose centre is
        near its own (a growing ring, LK's box barely scaling, still overlaps its proposal at 0.44).
    gate_distance : float
        Offline association considers proposals within this many of the ingredient's larger
        side of its predicted centre (MDP_Tracking: 3 widths).
    gate_ratio : float
        ... whose size is within this ratio (smaller over larger; MDP_Tracking's height ratio 0.6):
        both sides for invariant ingredients, the larger side for variant ones (their width changes).
    gate_across : float
        A variant ingredient whose box is elongated (aspect >= 3) is linked only to boxes whose
        centre lies within this many of the thicker of the two boxes' thin sides across it, plus 2
        px: a strip does not move across between slices (a pipe's cut moves along its axis's
        horizontal direction, which is the strip's length), and a long box's distance gate of
        3 lengths would link it to any pipe of a rack (0: no such gate).
    association_templates : int
        Templates used for the association feature (the last ones; at most K).
    min_frames : int
        Tracks with fewer Online frames are not reported.
    """

    e0: float = 10.0
    e1: float = 0.25
    e2: float = 0.0
    T: int = 3
    K: int = 10
    cover_iou: float = 0.5
    snap_iou: float = 0.4
    gate_distance: float = 3.0
    gate_ratio: float = 0.5
    gate_across: float = 1.0
    association_templates: int = 5
    min_frames: int = 2

    def __post_init__(self) -> None:
        if not self.e0 > 0:
            raise ParameterError(f"e0 = {self.e0}: the FB threshold must be > 0 pixels")
        if self.T < 0 or self.K < 2 or self.min_frames < 1:
            raise ParameterError(f"T = {self.T}, K = {self.K}, min_frames = {self.min_frames}: need T >= 0, K >= 2, "
                                 "min_frames >= 1")
        if not 1 <= self.association_templates <= self.K:
            raise ParameterError(f"association_templates = {self.association_templates}: must be 1..K")
        for name in ("cover_iou", "snap_iou", "gate_ratio"):
            v = getattr(self, name)
            if not 0 < v <= 1:
                raise ParameterError(f"{name} = {v}: must be in (0, 1]")
        if self.gate_across < 0:
            raise ParameterError(f"gate_across = {self.gate_across}: must be >= 0 (0: no gate across strips)")


@dataclass(frozen=True, eq=False)
class TrackerModel:
    """Everything the tracker learns: the two linear SVMs, their normalisers and the thresholds.

    Attributes
    ----------
    positive_w : (6,) float64
    positive_b : float
    offline_w : (14,) float64
    offline_b : float
    max_size : (float, float)
        ``max_w, max_h`` of the Positive feature, pixels.
    max_score : float
    params : TrackerParams
    lk : LKParams
    """

    positive_w: np.ndarray
    positive_b: float
    offline_w: np.ndarray
    offline_b: float
    max_size: tuple[float, float]
    max_score: float
    params: TrackerParams = field(default_factory=TrackerParams)
    lk: LKParams = field(default_factory=LKParams)

    def __post_init__(self) -> None:
        pw = np.asarray(self.positive_w, dtype=np.float64).reshape(-1)
        ow = np.asarray(self.offline_w, dtype=np.float64).reshape(-1)
        if len(pw) != POSITIVE_DIM or len(ow) != ASSOCIATION_DIM:
            raise ParameterError(f"tracker weights of length {len(pw)} and {len(ow)}: need {POSITIVE_DIM} and "
                                 f"{ASSOCIATION_DIM}")
        if not (self.max_score > 0 and min(self.max_size) > 0):
            raise ParameterError(f"max_size {self.max_size} and max_score {self.max_score} must be > 0")
        object.__setattr__(self, "positive_w", pw)
        object.__setattr__(self, "offline_w", ow)

    def with_params(self, **changes) -> "TrackerModel":
        """The same SVMs with other thresholds."""
        return TrackerModel(self.positive_w, self.positive_b, self.offline_w, self.offline_b, self.max_size,
                            self.max_score, TrackerParams(**{**asdict(self.params), **changes}), self.lk)

    def positive_score(self, v: np.ndarray) -> np.ndarray:
        """``w_P . v + b_P`` of (n, 6) features: > 0 means Online (eq. 4)."""
        return np.asarray(v) @ self.positive_w + self.positive_b

    def offline_score(self, v: np.ndarray) -> np.ndarray:
        """``w_off . v + b_off`` of (n, 14) features: >= 0 means linked (eq. 6)."""
        return np.asarray(v) @ self.offline_w + self.offline_b


@dataclass(frozen=True, eq=False)
class Track:
    """One cylinder's ingredients.

    Attributes
    ----------
    id : int
        1-based, in order of the first frame.
    variant : bool
        Orientation label (the majority of its proposals' labels).
    frames : (n,) int64
        Consecutive frames from the first to the last Online frame.
    boxes : (n, 4) float64
    scores : (n,) float64
        The proposal score behind each box (interpolated or template-only boxes: the track's mean).
    online : (n,) bool
        False for frames bridged by association (boxes interpolated).
    ended : int or None
        The frame the MDP went Negative (None when it reached the end of the sequence).
    """

    id: int
    variant: bool
    frames: np.ndarray
    boxes: np.ndarray
    scores: np.ndarray
    online: np.ndarray
    ended: int | None

    @property
    def orientation(self) -> str:
        return "variant" if self.variant else "invariant"


@dataclass(frozen=True)
class AssociationEvent:
    """One Offline ingredient's association decision (what the trainer learns from).

    Attributes
    ----------
    frame : int
    target : int
        The MDP's internal key (stable through the run).
    last_frame : int
        Its last Online frame.
    last_box : (4,)
    candidates : (m,) int
        Indices into the frame's proposals that passed the gate.
    features : (m, 14)
    chosen : int or None
        The index (into the frame's proposals) it was linked to.
    """

    frame: int
    target: int
    last_frame: int
    last_box: np.ndarray
    candidates: np.ndarray
    features: np.ndarray
    chosen: int | None


@dataclass(frozen=True)
class TrackingResult:
    """The tracker's output for one sequence.

    Attributes
    ----------
    tracks : list of Track
    states : list of (frame, id, state)
        The MDP state of each reported track per frame: Online where tracked or associated, Offline
        in bridged gaps and in the frames before it went Negative, Negative in that frame.
    counts : dict
        Proposals, MDPs started (Positive), accepted (Online), associations, tracks reported.
    """

    tracks: list[Track]
    states: list[tuple[int, int, str]]
    counts: dict


class _Target:
    """One MDP's mutable state during a run (internal)."""

    def __init__(self, key: int, frame: int, box: np.ndarray, score: float, variant: bool, k: int) -> None:
        self.key = key
        self.variant_votes = [bool(variant)]
        self.state = "Online"
        self.frames: list[int] = [frame]
        self.boxes: list[np.ndarray] = [np.asarray(box, dtype=np.float64)]
        self.scores: list[float] = [float(score)]
        self.online: list[bool] = [True]
        self.templates: deque[tuple[int, np.ndarray]] = deque([(frame, self.boxes[0])], maxlen=k)
        self.offline_since: int | None = None
        self.ended: int | None = None

    @property
    def variant(self) -> bool:
        return sum(self.variant_votes) * 2 > len(self.variant_votes)

    @property
    def box(self) -> np.ndarray:
        return self.boxes[-1]

    @property
    def last_frame(self) -> int:
        return self.frames[-1]

    def predicted_centre(self, frame: int) -> np.ndarray:
        """The centre moved by the linear velocity of the past Online boxes."""
        idx = [i for i, o in enumerate(self.online) if o][-5:]
        c = np.array([self.boxes[i][:2] - 1 + (self.boxes[i][2:] - 1) / 2 for i in idx])
        f = np.array([self.frames[i] for i in idx], dtype=np.float64)
        v = (c[-1] - c[0]) / (f[-1] - f[0]) if len(idx) >= 2 and f[-1] > f[0] else np.zeros(2)
        return c[-1] + v * (frame - f[-1])

    def add(self, frame: int, box: np.ndarray, score: float, *, variant: bool | None = None) -> None:
        """An Online box at ``frame``; a gap since the last box is filled by interpolation."""
        last, lb, ls = self.frames[-1], self.boxes[-1], self.scores[-1]
        for g in range(last + 1, frame):
            t = (g - last) / (frame - last)
            self.frames.append(g)
            self.boxes.append((1 - t) * lb + t * np.asarray(box, dtype=np.float64))
            self.scores.append((1 - t) * ls + t * score)
            self.online.append(False)
        self.frames.append(frame)
        self.boxes.append(np.asarray(box, dtype=np.float64))
        self.scores.append(float(score))
        self.online.append(True)
        if variant is not None:
            self.variant_votes.append(bool(variant))
        self.templates.append((frame, self.boxes[-1]))

    def drop_last(self) -> None:
        """Take back the last box (it was a duplicate of another ingredient's)."""
        self.frames.pop()
        self.boxes.pop()
        self.scores.pop()
        self.online.pop()
        self.templates.pop()
        while not self.online[-1]:        # and the interpolated frames before it
            self.frames.pop()
            self.boxes.pop()
            self.scores.pop()
            self.online.pop()

    def areas(self) -> list[float]:
        """Box areas of the past K Online frames, oldest first."""
        return [float(b[2] * b[3]) for _, b in self.templates]


def area_change(areas: list[float] | np.ndarray) -> float:
    """``e_mean`` of 5.3.1: the mean of |O_{k+1} - O_k| over consecutive areas, relative to their mean
    (nan with fewer than two areas)."""
    a = np.asarray(areas, dtype=np.float64)
    if len(a) < 2:
        return float("nan")
    return float(np.mean(np.abs(np.diff(a))) / max(float(a.mean()), 1e-9))


class MDPTracker:
    """Runs Algorithm 1 over a sequence.

    Parameters
    ----------
    model : TrackerModel
    """

    def __init__(self, model: TrackerModel) -> None:
        self.model = model
        self.lk = TemplateTracker(params=model.lk)

    def track(self, image_at: Callable[[int], np.ndarray], n_frames: int, proposals: Proposals, *,
              observer: Callable[[AssociationEvent], None] | None = None,
              progress: Callable[[str, int, int], None] | None = None) -> TrackingResult:
        """Track every cylinder of a sequence.

        Parameters
        ----------
        image_at : callable
            ``image_at(frame)`` gives the (H, W) uint8 slice of a 1-based frame.
        n_frames : int
        proposals : Proposals
            The cascade's proposals (``det/proposals.csv``).
        observer : callable, optional
            Called with every :class:`AssociationEvent` (the trainer's mistake-driven loop).
        progress : callable, optional
            ``progress("tracking", frame, n_frames)``.
        """
        p, m = self.model.params, self.model
        order = np.argsort(proposals.frame, kind="stable")
        fr = np.asarray(proposals.frame)[order]
        starts = np.searchsorted(fr, np.arange(1, n_frames + 2), side="left")
        all_boxes = np.asarray(proposals.boxes, dtype=np.float64)[order]
        all_scores = np.asarray(proposals.scores, dtype=np.float64)[order]
        all_variant = np.array([proposals.orientation[i] == "variant" for i in order], bool)
        targets: list[_Target] = []
        done: list[_Target] = []
        cache: dict[int, np.ndarray] = {}
        keep_back = p.K + p.T + 2
        counts = {"proposals": int(len(order)), "positive": 0, "online": 0, "associations": 0}
        prev = None
        shape = None
        for f in range(1, n_frames + 1):
            raw = np.asarray(image_at(f))
            if shape is None:
                shape = raw.shape[:2]
            cur = self.lk.prepare(raw)
            cache[f] = cur
            for old in [k for k in cache if k < f - keep_back]:
                del cache[old]
            a, b = starts[f - 1], starts[f]
            P, S, V = all_boxes[a:b], all_scores[a:b], all_variant[a:b]
            covered = np.zeros(len(P), bool)
            # ---- Online ingredients: template tracking and the rule of eq. 5
            for t in [t for t in targets if t.state == "Online"]:
                ok = False
                if prev is not None and t.last_frame == f - 1:
                    step = self.lk.step_prepared(prev, cur, raw, tuple(t.box))
                    if step.ok and step.fb_error < p.e0:
                        box, score, var = np.asarray(step.box), float(np.mean(t.scores)), None
                        j = self._snap(box, P)
                        if j is not None:
                            box, score, var = P[j].copy(), float(S[j]), bool(V[j])
                        change = area_change(t.areas()[-(p.K - 1):] + [float(box[2] * box[3])])
                        if t.variant:
                            ok = not (len(t.templates) >= 2 and change <= p.e2)
                        else:
                            ok = not (change >= p.e1)
                        if ok:
                            t.add(f, box, score, variant=var)
                            if len(P):
                                covered |= iou_matrix(box[None], P)[0] >= p.cover_iou
                if not ok:
                    t.state, t.offline_since = "Offline", f
            self._suppress_duplicates(targets, f)
            # ---- Offline ingredients: association with the proposals no Online ingredient covers
            offline = [t for t in targets if t.state == "Offline"]
            free = np.flatnonzero(~covered)
            if offline and len(free):
                cost = np.full((len(offline), len(free)), _BIG)
                events = []
                for i, t in enumerate(offline):
                    cand = self._gate(t, f, P[free])
                    feats = np.zeros((0, ASSOCIATION_DIM))
                    if len(cand):
                        tmpl = [(cache[k], tuple(bx)) for k, bx in list(t.templates)[-p.association_templates:]
                                if k in cache]
                        if tmpl:
                            feats = association_features(
                                self.lk, tmpl, cur, P[free[cand]], S[free[cand]], V[free[cand]],
                                last_box=t.box, predicted_centre=t.predicted_centre(f), variant=t.variant,
                                max_score=m.max_score)
                            sc = m.offline_score(feats)
                            ok = sc >= 0
                            cost[i, cand[ok]] = -sc[ok]
                        else:
                            cand = cand[:0]
                    events.append((t, free[cand], feats))
                rows, cols = linear_sum_assignment(cost)
                chosen: dict[int, int] = {}
                for r, c in zip(rows, cols):
                    if cost[r, c] < _BIG:
                        chosen[r] = int(free[c])
                for i, (t, cand, feats) in enumerate(events):
                    j = chosen.get(i)
                    if observer is not None and len(cand):
                        observer(AssociationEvent(f, t.key, t.last_frame, t.box.copy(), cand, feats, j))
                    if j is not None:
                        t.add(f, P[j].copy(), float(S[j]), variant=bool(V[j]))
                        t.state, t.offline_since = "Online", None
                        covered |= iou_matrix(P[j][None], P)[0] >= p.cover_iou
                        counts["associations"] += 1
            for t in [t for t in targets if t.state == "Offline"]:
                if f - t.offline_since + 1 > p.T:
                    t.state, t.ended = "Negative", f
            done += [t for t in targets if t.state == "Negative"]
            targets = [t for t in targets if t.state != "Negative"]
            # ---- new MDPs: Positive -> Online or Negative by the Positive SVM (eq. 4)
            new = np.flatnonzero(~covered)
            if len(new):
                counts["positive"] += len(new)
                v = positive_features(P[new], S[new], V[new], image_size=(shape[1], shape[0]),
                                      max_size=m.max_size, max_score=m.max_score)
                accept = new[m.positive_score(v) > 0]
                taken = np.zeros(len(P), bool)
                for j in accept[np.argsort(-S[accept], kind="stable")]:
                    if taken[j]:
                        continue
                    targets.append(_Target(len(targets) + len(done) + 1, f, P[j], float(S[j]), bool(V[j]), p.K))
                    taken |= iou_matrix(P[j][None], P)[0] >= p.cover_iou
                    counts["online"] += 1
            prev = cur
            if progress is not None:
                progress("tracking", f, n_frames)
        done += targets
        return self._result(done, counts)

    def _suppress_duplicates(self, targets: list[_Target], frame: int) -> None:
        """Two Online ingredients on one cylinder (IoU >= ``cover_iou``): the one tracked for fewer
        frames goes Offline (MDP_Tracking does the same with trackers that overlap), and its box of
        this frame is taken back."""
        p = self.model.params
        online = [t for t in targets if t.state == "Online" and t.last_frame == frame]
        online.sort(key=lambda t: (-sum(t.online), t.key))
        kept: list[np.ndarray] = []
        for t in online:
            if kept and iou_matrix(t.box[None], np.array(kept))[0].max() >= p.cover_iou:
                t.drop_last()
                t.state, t.offline_since = "Offline", frame
            else:
                kept.append(t.box)

    def _snap(self, box: np.ndarray, P: np.ndarray) -> int | None:
        """The proposal a tracked box takes its extent from: the best IoU >= ``snap_iou`` among those
        whose centre is within a quarter of the larger side of the box's centre (LK moves a box well
        but barely scales it: a ring that grows keeps its centre)."""
        if not len(P):
            return None
        ious = iou_matrix(box[None], P)[0]
        c = box[:2] + (box[2:] - 1) / 2
        cp = P[:, :2] + (P[:, 2:] - 1) / 2
        near = np.linalg.norm(cp - c, axis=1) <= 0.25 * max(float(box[2:].max()), 2.0)
        ok = (ious >= self.model.params.snap_iou) & near
        if not ok.any():
            return None
        return int(np.flatnonzero(ok)[np.argmax(ious[ok])])

    def _gate(self, t: _Target, frame: int, boxes: np.ndarray) -> np.ndarray:
        """Indices of the boxes an Offline ingredient may be linked to: the distance and size gates,
        and the area rule of eq. 5 (an ingredient Online again must satisfy it, so a sphere's ring,
        sent Offline by the rule, is not linked straight back to the ring that broke it)."""
        p = self.model.params
        if not len(boxes):
            return np.zeros(0, np.int64)
        lb = t.box
        centres = boxes[:, :2] - 1 + (boxes[:, 2:] - 1) / 2
        predicted = t.predicted_centre(frame)
        dist = np.linalg.norm(centres - predicted, axis=1)
        near = dist <= p.gate_distance * max(float(lb[2:].max()), 3.0)
        rw = np.minimum(boxes[:, 2], lb[2]) / np.maximum(boxes[:, 2], lb[2])
        rh = np.minimum(boxes[:, 3], lb[3]) / np.maximum(boxes[:, 3], lb[3])
        past = t.areas()[-(p.K - 1):]
        change = np.array([area_change(past + [float(b[2] * b[3])]) for b in boxes])
        if t.variant:
            big, lbig = boxes[:, 2:].max(axis=1), lb[2:].max()
            size = np.minimum(big, lbig) / np.maximum(big, lbig) >= p.gate_ratio
            rule = np.ones(len(boxes), bool) if len(past) < 2 else change > p.e2
            thin = int(np.argmin(lb[2:]))                   # 0: the box is long along x (thin in y is 1)
            if p.gate_across > 0 and lb[2 + 1 - thin] >= 3 * lb[2 + thin]:
                across = np.abs(centres[:, thin] - predicted[thin])
                near &= across <= p.gate_across * np.maximum(boxes[:, 2 + thin], lb[2 + thin]) + 2.0
        else:
            size = (rw >= p.gate_ratio) & (rh >= p.gate_ratio)
            rule = ~(change >= p.e1)
        return np.flatnonzero(near & size & rule)

    def _result(self, done: list[_Target], counts: dict) -> TrackingResult:
        p = self.model.params
        keep = [t for t in done if sum(t.online) >= p.min_frames]
        keep.sort(key=lambda t: (t.frames[0], t.key))
        tracks, states = [], []
        for tid, t in enumerate(keep, start=1):
            tracks.append(Track(tid, t.variant, np.array(t.frames, np.int64), np.array(t.boxes),
                                np.array(t.scores), np.array(t.online, bool), t.ended))
            for f, o in zip(t.frames, t.online):
                states.append((f, tid, "Online" if o else "Offline"))
            if t.ended is not None:
                for f in range(t.frames[-1] + 1, t.ended):
                    states.append((f, tid, "Offline"))
                states.append((t.ended, tid, "Negative"))
        states.sort()
        counts = {**counts, "tracks": len(tracks)}
        return TrackingResult(tracks, states, counts)


def write_results(folder, result: TrackingResult, *, cylinder_of: dict[int, int] | None = None) -> None:
    """Write ``SEQ/results/`` (tracks.txt, tracks.csv, states.csv) of a tracking result.

    Parameters
    ----------
    folder : SequenceFolder
    result : TrackingResult
    cylinder_of : dict of int to int, optional
        Track id -> the id of its cylinder in ``cylinders.json``.
    """
    cylinder_of = cylinder_of or {}
    fr = [t.frames for t in result.tracks]
    table = MotTable.results(np.concatenate(fr) if fr else np.zeros(0),
                             np.concatenate([np.full(len(t.frames), t.id) for t in result.tracks]) if fr else np.zeros(0),
                             np.concatenate([t.boxes for t in result.tracks]) if fr else np.zeros((0, 4)),
                             np.concatenate([t.scores for t in result.tracks]) if fr else np.zeros(0))
    rows = [ResultTrack(t.id, t.orientation, cylinder_of.get(t.id), int(t.frames[0]), int(t.frames[-1]))
            for t in result.tracks]
    folder.write_results(table, rows, result.states)
