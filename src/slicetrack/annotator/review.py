"""Reviewing a detection output, without Qt: cylinders with a status, their tracks, truth, saving.

A :class:`Review` reads only the contract's detection output folder ``OUT/`` (``cylinders.json``
and one sequence folder ``seq-<axis>/`` per slicing axis with ``det/`` and ``results/``). Each
detected cylinder gets a status (``pending`` until a person accepts or rejects it); each sequence's
tracker result becomes an annotation :class:`Document`, so a track is corrected with the annotation
tools, and the app recovers its cylinder again and hands it back (:meth:`Review.replace`).

Saving writes the reviewed set and the training data the corrections make:

``OUT/review/cylinders.json``, ``cylinders.csv``
    The accepted cylinders (contract rows, ids kept from the detection; a corrected one has its new
    geometry). A reviewed set is a truth file ``slicetrack evaluate cylinders`` reads.
``OUT/review/state.json``
    Every cylinder with its status, every sequence's document: reopening restores the review (a
    state from an earlier ``detect`` into the same folder is set aside, see :attr:`Review.note`).
``OUT/seq-<axis>/gt/``
    The ground truth of the sequence: the tracks of accepted cylinders, with their orientation, the
    matched truth cylinder's id as ``cylinder_id`` when a truth is loaded (the contract's scene
    instance id; empty otherwise) and ``det:<cylinder id>`` in the note, so
    ``slicetrack train detector --sequences OUT/seq-z`` retrains on the corrections.
    Tracks of pending cylinders are left out (they would teach the detector that pipes are background),
    so accept every true pipe before retraining.

Observers (``subscribe``) are told ``"selection"``, ``"status"``, ``"cylinders"`` or ``"truth"``
with the cylinder id concerned (None for many).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from slicetrack.annotator.model import Box, Document
from slicetrack.annotator.storage import document_from_gt, document_from_json, document_to_json, save_document
from slicetrack.datasets import sidecars
from slicetrack.datasets.cylinders_file import read_cylinders_json, write_cylinders_csv, write_cylinders_json
from slicetrack.datasets.hashing import file_hash
from slicetrack.datasets.mot import MotTable
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.errors import SlicetrackError
from slicetrack.geometry.cylinders import Cylinder, crossing_extent, perpendicular_basis
from slicetrack.slicing.mapping import SliceMapping

__all__ = ["Review", "ReviewSequence", "Entry", "ReviewError", "STATUSES", "REVIEW_DIR", "STATE_NAME"]

#: The status of a detected cylinder under review.
STATUSES = ("pending", "accepted", "rejected")
REVIEW_DIR = "review"
STATE_NAME = "state.json"
STATE_FORMAT = 1


class ReviewError(SlicetrackError):
    """A folder that is not a detection output, or a review state that does not belong to it."""


@dataclass(frozen=True)
class Entry:
    """One cylinder under review.

    Attributes
    ----------
    cylinder : Cylinder
        Its geometry (the detection's, or the corrected one).
    status : {"pending", "accepted", "rejected"}
    corrected : bool
        Its track was corrected and the cylinder recovered again (or a person drew it).
    parent : int or None
        For a piece a recovery cut off at a flange: the cylinder it was cut from (a recovery of that
        cylinder replaces its pieces).
    """

    cylinder: Cylinder
    status: str = "pending"
    corrected: bool = False
    parent: int | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status {self.status!r}: expected one of {', '.join(STATUSES)}")

    @property
    def id(self) -> int:
        return self.cylinder.id


@dataclass(eq=False)
class ReviewSequence:
    """One slicing axis of the output: its folder, mapping, tracker states and the track document.

    Attributes
    ----------
    name : str
        ``"z"`` for ``seq-z``.
    folder : SequenceFolder
    mapping : SliceMapping
    document : Document
        The tracker's tracks (every box a keyframe), labelled with orientation and cylinder id.
    states : dict of (int, int) to str
        ``(frame, track id)`` -> MDP state (``results/states.csv``).
    """

    name: str
    folder: SequenceFolder
    mapping: SliceMapping
    document: Document
    states: dict[tuple[int, int], str] = field(default_factory=dict)

    def cylinder_frames(self, cyl: Cylinder) -> tuple[int, int] | None:
        """First and last frame whose plane cuts the cylinder's surface, or None when none does."""
        m = self.mapping
        c = m.world_to_abc(np.stack([cyl.p0, cyl.p1]))[:, 2]
        # the surface spans its crossing extent along the axis, centred on the axis's mid-point
        reach = crossing_extent(cyl, m.axis) / 2 + m.half_width
        lo = math.ceil((c.mean() - reach - m.c_min) / m.interval)
        hi = math.floor((c.mean() + reach - m.c_min) / m.interval)
        lo, hi = max(lo, 1), min(hi, m.frames)
        return (lo, hi) if lo <= hi else None

    def section_box(self, cyl: Cylinder, frame: int) -> Box | None:
        """The box a cylinder's surface leaves in a frame (the extent of its surface within the
        frame's half width, as a gt box is the extent of its points), or None when it misses it."""
        m = self.mapping
        d = cyl.axis
        length = cyl.length
        ca = float((cyl.p0 - m.origin) @ m.axis)
        slope = float(d @ m.axis)
        sin = math.sqrt(max(0.0, 1.0 - slope * slope))
        cf = float(m.frame_c(frame))
        reach = m.half_width + cyl.radius * sin
        # the axis positions t in [0, length] whose ring can reach the slab |c - cf| <= half_width
        if abs(slope) < 1e-9:
            if abs(ca - cf) > reach:
                return None
            t0, t1 = 0.0, length
        else:
            lo, hi = sorted(((cf - reach - ca) / slope, (cf + reach - ca) / slope))
            t0, t1 = max(lo, 0.0), min(hi, length)
            if t0 > t1:
                return None
        n_t = int(np.clip((t1 - t0) / (m.pixel / 2), 2, 1500))
        t = np.linspace(t0, t1, n_t)
        e1, e2 = perpendicular_basis(d)
        a = np.linspace(0, 2 * np.pi, 96, endpoint=False)
        ring = cyl.radius * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
        pts = (cyl.p0 + t[:, None, None] * d + ring[None]).reshape(-1, 3)
        cpr = m.world_to_pixel(pts)
        inside = np.abs(m.c_min + cpr[:, 2] * m.interval - cf) <= m.half_width
        if not inside.any():
            return None
        col, row = np.floor(cpr[inside, 0]), np.floor(cpr[inside, 1])
        c0, c1 = max(col.min(), 0), min(col.max(), m.width - 1)
        r0, r1 = max(row.min(), 0), min(row.max(), m.height - 1)
        if c0 > c1 or r0 > r1:
            return None
        return Box(float(c0 + 1), float(r0 + 1), float(c1 - c0 + 1), float(r1 - r0 + 1))

    def state_at(self, frame: int, track: int) -> str | None:
        return self.states.get((frame, track))


def _load_sequence(path: Path) -> ReviewSequence:
    name = path.name[len("seq-"):]
    folder = SequenceFolder(path)
    info = folder.info
    mapping = SliceMapping.from_json(folder.slices_json())
    res = path / "results"
    if (res / "tracks.txt").is_file():
        table = folder.read_results()
        table = MotTable.gt(table.frame, table.ids, table.boxes)
        rows = sidecars.read_result_tracks(res / "tracks.csv") if (res / "tracks.csv").is_file() else []
        labels = [sidecars.TrackInfo(r.id, r.orientation, r.cylinder, "") for r in rows]
        doc = document_from_gt(table, labels, None, frames=info.length, width=info.width, height=info.height)
    else:
        doc = Document(info.length, info.width, info.height)
    states = {}
    if (res / "states.csv").is_file():
        states = {(f, i): s for f, i, s in sidecars.read_states(res / "states.csv")}
    return ReviewSequence(name, folder, mapping, doc, states)


class Review:
    """The review of one detection output folder.

    Parameters
    ----------
    out : str or Path
        ``OUT/`` of ``slicetrack detect``.
    restore : bool
        Restore ``OUT/review/state.json`` when there is one (statuses, corrections, edited tracks).

    Raises
    ------
    ReviewError
        No ``cylinders.json`` or no ``seq-*`` folder, or a state file that is corrupt.
    """

    def __init__(self, out: str | Path, *, restore: bool = True) -> None:
        self.out = Path(out)
        if not (self.out / "cylinders.json").is_file():
            raise ReviewError(f"{self.out}: no cylinders.json (not a `slicetrack detect` output folder)")
        rows, self.meta = read_cylinders_json(self.out / "cylinders.json")
        seqs = sorted(p for p in self.out.glob("seq-*") if p.is_dir() and (p / "seqinfo.ini").is_file())
        if not seqs:
            raise ReviewError(f"{self.out}: no seq-<axis>/ sequence folder")
        # z first: the map view is where people start
        seqs.sort(key=lambda p: (p.name != "seq-z", p.name))
        self.sequences: dict[str, ReviewSequence] = {}
        for p in seqs:
            s = _load_sequence(p)
            self.sequences[s.name] = s
        self.entries: dict[int, Entry] = {int(r["id"]): Entry(Cylinder.from_json(r)) for r in rows}
        self.selected: int | None = None
        self.truth: list[Cylinder] = []
        self.truth_of: dict[int, int] = {}          # detection id -> truth id
        self.revision = 0
        self.saved_revision = 0
        #: what opening found worth telling (an outdated review state set aside), else ""
        self.note = ""
        self._observers: list[Callable[[str, int | None], None]] = []
        self.detection_key = self._detection_key()
        if restore and self.state_path.is_file():
            self._restore()

    def _detection_key(self) -> dict:
        """Hashes of what a review state belongs to: ``cylinders.json`` and each ``results/tracks.txt``."""
        key = {"cylinders.json": file_hash(self.out / "cylinders.json")}
        for n, s in self.sequences.items():
            t = s.folder.path / "results" / "tracks.txt"
            key[f"seq-{n}"] = file_hash(t) if t.is_file() else ""
        return key

    # ------------------------------------------------------------------ observers
    def subscribe(self, callback: Callable[[str, int | None], None]) -> None:
        """``callback(what, cylinder_id)`` after each change."""
        self._observers.append(callback)

    def _emit(self, what: str, cid: int | None = None) -> None:
        if what != "selection":
            self.revision += 1
        for cb in list(self._observers):
            cb(what, cid)

    @property
    def dirty(self) -> bool:
        return self.revision != self.saved_revision

    # ------------------------------------------------------------------ queries
    @property
    def state_path(self) -> Path:
        return self.out / REVIEW_DIR / STATE_NAME

    def ids(self) -> list[int]:
        return sorted(self.entries)

    def cylinder(self, cid: int) -> Cylinder:
        return self._entry(cid).cylinder

    def status(self, cid: int) -> str:
        return self._entry(cid).status

    def _entry(self, cid: int) -> Entry:
        try:
            return self.entries[cid]
        except KeyError:
            raise KeyError(f"no cylinder {cid}") from None

    def cylinders(self, statuses: Iterable[str] = STATUSES) -> list[Cylinder]:
        """The cylinders with one of ``statuses``, by id."""
        keep = set(statuses)
        return [self.entries[i].cylinder for i in self.ids() if self.entries[i].status in keep]

    def counts(self) -> dict[str, int]:
        """Cylinders per status."""
        out = dict.fromkeys(STATUSES, 0)
        for e in self.entries.values():
            out[e.status] += 1
        return out

    def rows(self) -> list[dict]:
        """One row per cylinder for a table: id, status, radius, length, orientation, points, score, truth."""
        out = []
        for i in self.ids():
            e = self.entries[i]
            c = e.cylinder
            out.append({"id": i, "status": e.status, "radius": c.radius, "length": c.length,
                        "orientation": c.orientation, "points": c.n_points, "score": c.score,
                        "corrected": e.corrected, "truth": self.truth_status(i)})
        return out

    def tracks_of(self, cid: int, seq: str) -> list[int]:
        """Track ids of ``seq`` that made cylinder ``cid``.

        The tracker's ``tracks.csv`` names one cylinder per track; a cylinder cut from a track at a
        flange is not named there, so the tracks whose box holds the projection of its mid-point in
        the frame there are taken instead.
        """
        s = self.sequences[seq]
        named = [t.id for t in s.document.tracks.values() if t.cylinder_id == cid]
        if named:
            return sorted(named)
        cyl = self.cylinder(cid)
        parent = self.entries[cid].parent
        col, row, fr = s.mapping.world_to_pixel(cyl.midpoint[None])[0]
        frame = int(round(fr))
        hits = []
        for tid, box, _ in s.document.boxes_in(frame) if 1 <= frame <= s.document.frames else []:
            owner = s.document.tracks[tid].cylinder_id
            if owner is not None and owner != parent and owner in self.entries:
                continue                       # another cylinder's track
            if box.left - 1 <= col <= box.right - 1 and box.top - 1 <= row <= box.bottom - 1:
                hits.append(tid)
        return hits

    def cylinder_of(self, seq: str, track: int) -> int | None:
        """The cylinder a track of ``seq`` made (None for a track without one)."""
        t = self.sequences[seq].document.tracks.get(track)
        cid = None if t is None else t.cylinder_id
        return cid if cid in self.entries else None

    def home_in(self, cid: int, name: str) -> tuple[int, int] | None:
        """``(frame, track)`` where to show a cylinder in sequence ``name``: its first track there and
        that track's first frame the cylinder crosses (a track can run on beyond its cylinder, over a
        neighbouring pipe the fit left out), else the track's first frame; None without a track there.
        """
        s = self.sequences[name]
        on = s.cylinder_frames(self.cylinder(cid))
        for tid in self.tracks_of(cid, name):
            track = s.document.tracks[tid]
            span = track.span()
            if span is None:
                continue
            inside = [] if on is None else [f for f in track.frames() if on[0] <= f <= on[1]]
            return (inside[0] if inside else span[0]), tid
        return None

    def home_of(self, cid: int) -> tuple[str, int, int | None]:
        """Where to show a cylinder: ``(sequence, frame, track)``.

        :meth:`home_in` the first sequence holding one of its tracks; a cylinder without a track
        opens at the first frame it crosses in the first sequence.
        """
        for name in self.sequences:
            home = self.home_in(cid, name)
            if home is not None:
                return name, home[0], home[1]
        cyl = self.cylinder(cid)
        for name, s in self.sequences.items():
            span = s.cylinder_frames(cyl)
            if span is not None:
                return name, span[0], None
        name = next(iter(self.sequences))
        return name, 1, None

    # ------------------------------------------------------------------ changes
    def select(self, cid: int | None) -> None:
        """Select a cylinder (None: nothing); observers hear ``"selection"`` only on a change."""
        if cid is not None and cid not in self.entries:
            cid = None
        if cid != self.selected:
            self.selected = cid
            self._emit("selection", cid)

    def set_status(self, cid: int, status: str) -> None:
        """Accept, reject or reset one cylinder."""
        e = self._entry(cid)
        if status not in STATUSES:
            raise ValueError(f"status {status!r}: expected one of {', '.join(STATUSES)}")
        if e.status != status:
            self.entries[cid] = replace(e, status=status)
            self._emit("status", cid)

    def next_id(self) -> int:
        return max(self.entries, default=0) + 1

    def replace(self, cid: int, cylinders: Sequence[Cylinder], *, status: str | None = None) -> list[int]:
        """Put recovered cylinders in place of ``cid``: the first keeps its id, more (pieces cut at
        flanges) get new ids, and the pieces an earlier recovery of ``cid`` made are dropped.

        Parameters
        ----------
        status : str, optional
            Of the new cylinders; by default the status ``cid`` had (a correction does not decide).

        Returns
        -------
        list of int
            The ids of the cylinders now standing for it.
        """
        old = self._entry(cid)
        if not cylinders:
            raise ValueError(f"cylinder {cid}: replace needs at least one cylinder")
        status = old.status if status is None else status
        for i in [i for i, e in self.entries.items() if e.parent == cid]:
            del self.entries[i]
            if self.selected == i:
                self.selected = cid
        ids = []
        for k, c in enumerate(cylinders):
            new = cid if k == 0 else self.next_id()
            self.entries[new] = Entry(replace(c, id=new), status, True, None if k == 0 else cid)
            ids.append(new)
        self._emit("cylinders", cid)
        return ids

    def add(self, cylinder: Cylinder, *, status: str = "accepted") -> int:
        """A new cylinder (a track the person drew, recovered); returns its id."""
        new = self.next_id()
        self.entries[new] = Entry(replace(cylinder, id=new), status, True)
        self._emit("cylinders", new)
        return new

    def link_track(self, seq: str, track: int, cid: int | None) -> None:
        """Record that a track of ``seq`` makes cylinder ``cid`` (a label, not an undoable edit)."""
        t = self.sequences[seq].document.tracks.get(track)
        if t is not None and t.cylinder_id != cid:
            t.cylinder_id = cid
            self.sequences[seq].document.changed("tracks", track)
            self._emit("cylinders", cid)

    # ------------------------------------------------------------------ truth
    def set_truth(self, truth: Sequence[Cylinder], matches: Iterable[tuple[int, int]]) -> None:
        """The truth to compare against and the matching ``(detection id, truth id)`` pairs."""
        self.truth = list(truth)
        self.truth_of = {int(d): int(t) for d, t in matches}
        self._emit("truth", None)

    def truth_status(self, cid: int) -> str | None:
        """``"true"`` (matches a truth cylinder), ``"false"``, or None when no truth is loaded."""
        if not self.truth:
            return None
        return "true" if cid in self.truth_of else "false"

    def missed(self) -> list[Cylinder]:
        """Truth cylinders no detection matches."""
        hit = set(self.truth_of.values())
        return [t for t in self.truth if t.id not in hit]

    # ------------------------------------------------------------------ saving
    def state(self) -> dict:
        """Everything to restore the review: cylinders with status, documents per sequence."""
        return {"format": STATE_FORMAT, "source": self.meta.get("source"), "detection": self.detection_key,
                "cylinders": [{**e.cylinder.to_json(), "status": e.status, "corrected": e.corrected,
                               "parent": e.parent} for e in (self.entries[i] for i in self.ids())],
                "sequences": {n: document_to_json(s.document) for n, s in self.sequences.items()}}

    def save_state(self) -> Path:
        """Write ``OUT/review/state.json`` atomically (the autosave of a review)."""
        path = self.state_path
        path.parent.mkdir(parents=True, exist_ok=True)
        sidecars.write_text_atomic(path, json.dumps(self.state(), indent=0))
        return path

    def _restore(self) -> None:
        try:
            data = json.loads(self.state_path.read_text(encoding="utf-8"))
            if data.get("format") != STATE_FORMAT:
                raise ReviewError(f"{self.state_path}: format {data.get('format')!r}, expected {STATE_FORMAT}")
            if data.get("detection") != self.detection_key:
                # detect ran again into this folder: the state describes cylinders that are gone
                stale = self.state_path.with_name(f"state.{time.strftime('%Y%m%d-%H%M%S')}.stale.json")
                os.replace(self.state_path, stale)
                self.note = (f"the review state belonged to an earlier detection in this folder; "
                             f"it was moved to {stale.name} and the review starts afresh")
                return
            entries = {}
            for row in data["cylinders"]:
                c = Cylinder.from_json(row)
                entries[c.id] = Entry(c, row.get("status", "pending"), bool(row.get("corrected", False)),
                                      row.get("parent"))
            docs = {n: document_from_json(d) for n, d in data["sequences"].items()}
        except ReviewError:
            raise
        except (OSError, ValueError, KeyError, TypeError, SlicetrackError) as exc:
            raise ReviewError(f"{self.state_path}: unreadable review state ({exc})") from None
        for n, doc in docs.items():
            if n in self.sequences:
                s = self.sequences[n]
                if (doc.frames, doc.width, doc.height) != (s.document.frames, s.document.width, s.document.height):
                    raise ReviewError(f"{self.state_path}: sequence {n} is {doc.frames} frames of {doc.width} x "
                                      f"{doc.height}, the folder's is {s.document.frames} of {s.document.width} x "
                                      f"{s.document.height}")
                s.document = doc
        self.entries = entries

    def save(self) -> dict[str, Path]:
        """Write the reviewed cylinders, the state and each sequence's gt (see the module docstring).

        Returns
        -------
        dict of str to Path
            ``"cylinders"``, ``"csv"``, ``"state"`` and ``"gt <axis>"`` for each sequence.
        """
        d = self.out / REVIEW_DIR
        d.mkdir(parents=True, exist_ok=True)
        accepted = self.cylinders(("accepted",))
        meta = {"units": "m", "source": self.meta.get("source"), "reviewed_from": str(self.out / "cylinders.json"),
                "counts": self.counts()}
        paths = {"cylinders": write_cylinders_json(d / "cylinders.json", accepted, meta=meta),
                 "csv": write_cylinders_csv(d / "cylinders.csv", accepted)}
        keep = {c.id for c in accepted}
        for name, s in self.sequences.items():
            gt = Document(s.document.frames, s.document.width, s.document.height)
            for tid, t in s.document.tracks.items():
                if t.cylinder_id in keep and t.span() is not None:
                    # the contract's cylinder_id is the scene's instance id: the truth's when one is
                    # loaded, else unknown; the reviewed cylinder's id goes into the note
                    det = t.cylinder_id
                    g = t.copy()
                    g.cylinder_id = self.truth_of.get(det)
                    g.note = f"det:{det}" + (f" {t.note}" if t.note else "")
                    gt.tracks[tid] = g
            save_document(gt, s.folder)
            paths[f"gt {name}"] = s.folder.path / "gt"
        paths["state"] = self.save_state()
        self.saved_revision = self.revision
        return paths
