"""The CSV sidecars beside the standard MOT files of a sequence folder (DESIGN.md section 3).

``gt/tracks.csv``, ``gt/keyframes.csv``, ``gt/labels.txt``, ``det/proposals.csv``,
``results/tracks.csv`` and ``results/states.csv``: small tables read and validated with the file and
line in every error, and written atomically.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slicetrack.datasets.mot import format_value
from slicetrack.errors import MotFormatError

__all__ = [
    "ORIENTATIONS", "STATES", "TrackInfo", "ResultTrack", "Proposals",
    "read_tracks", "write_tracks", "read_keyframes", "write_keyframes", "read_labels", "write_labels",
    "read_proposals", "write_proposals", "read_result_tracks", "write_result_tracks",
    "read_states", "write_states", "write_text_atomic",
]

ORIENTATIONS = ("invariant", "variant")
STATES = ("Positive", "Online", "Offline", "Negative")


@dataclass(frozen=True)
class TrackInfo:
    """One row of ``gt/tracks.csv``: a labelled track.

    Attributes
    ----------
    id : int
    orientation : {"invariant", "variant"} or ""
        Empty while a person has not labelled it yet (the annotator flags that).
    cylinder_id : int or None
        The synthetic scene's instance id, when known.
    note : str
    """

    id: int
    orientation: str = ""
    cylinder_id: int | None = None
    note: str = ""


@dataclass(frozen=True)
class ResultTrack:
    """One row of ``results/tracks.csv``."""

    id: int
    orientation: str
    cylinder: int | None
    first_frame: int
    last_frame: int


@dataclass(frozen=True, eq=False)
class Proposals:
    """Rows of ``det/proposals.csv``.

    Attributes
    ----------
    frame : (n,) int64
    boxes : (n, 4) float64
        ``left, top, width, height`` (MOT convention).
    scores : (n,) float64
    orientation : tuple of str
    """

    frame: np.ndarray
    boxes: np.ndarray
    scores: np.ndarray
    orientation: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.frame)


# ---------------------------------------------------------------------- helpers
def write_text_atomic(path: Path, text: str) -> Path:
    """Write a text file atomically (beside it, then renamed), creating its folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8", newline="")
    os.replace(tmp, path)
    return path


def _rows(path: Path, header: tuple[str, ...]):
    path = Path(path)
    if not path.exists():
        raise MotFormatError(f"{path}: no such file")
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        try:
            first = next(reader)
        except StopIteration:
            raise MotFormatError(f"{path}: empty file, expected the header {','.join(header)}") from None
        if tuple(h.strip() for h in first) != header:
            raise MotFormatError(f"{path}:1: header {','.join(first)!r}, expected {','.join(header)!r}")
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise MotFormatError(f"{path}:{lineno}: {len(row)} fields, expected {len(header)}")
            yield lineno, [c.strip() for c in row]


def _int(path: Path, lineno: int, name: str, text: str, *, minimum: int | None = None) -> int:
    try:
        value = float(text)
        if value != int(value):
            raise ValueError
        value = int(value)
    except (ValueError, OverflowError):
        raise MotFormatError(f"{path}:{lineno}: {name} {text!r} is not an integer") from None
    if minimum is not None and value < minimum:
        raise MotFormatError(f"{path}:{lineno}: {name} {value} must be >= {minimum}")
    return value


def _float(path: Path, lineno: int, name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise MotFormatError(f"{path}:{lineno}: {name} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise MotFormatError(f"{path}:{lineno}: {name} is not finite")
    return value


def _orientation(path: Path, lineno: int, text: str, *, allow_empty: bool) -> str:
    if text in ORIENTATIONS or (allow_empty and text == ""):
        return text
    raise MotFormatError(f"{path}:{lineno}: orientation {text!r}, expected invariant or variant")


def _csv(header: tuple[str, ...], rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


# ---------------------------------------------------------------------- gt/tracks.csv
_TRACKS = ("id", "orientation", "cylinder_id", "note")


def read_tracks(path: str | Path) -> list[TrackInfo]:
    """``gt/tracks.csv``: one :class:`TrackInfo` per row, ids unique."""
    path = Path(path)
    out, seen = [], set()
    for lineno, (tid, orient, cyl, note) in _rows(path, _TRACKS):
        t = _int(path, lineno, "id", tid, minimum=1)
        if t in seen:
            raise MotFormatError(f"{path}:{lineno}: track id {t} appears twice")
        seen.add(t)
        out.append(TrackInfo(t, _orientation(path, lineno, orient, allow_empty=True),
                             _int(path, lineno, "cylinder_id", cyl) if cyl else None, note))
    return out


def write_tracks(path: str | Path, tracks: list[TrackInfo]) -> Path:
    """Write ``gt/tracks.csv`` sorted by id."""
    rows = [(t.id, t.orientation, "" if t.cylinder_id is None else t.cylinder_id, t.note)
            for t in sorted(tracks, key=lambda t: t.id)]
    return write_text_atomic(Path(path), _csv(_TRACKS, rows))


# ---------------------------------------------------------------------- gt/keyframes.csv
_KEYFRAMES = ("frame", "id")


def read_keyframes(path: str | Path) -> np.ndarray:
    """``gt/keyframes.csv`` as an (n, 2) int64 array of ``frame, id``."""
    path = Path(path)
    rows = [(_int(path, ln, "frame", f, minimum=1), _int(path, ln, "id", i, minimum=1))
            for ln, (f, i) in _rows(path, _KEYFRAMES)]
    return np.asarray(rows, dtype=np.int64).reshape(-1, 2)


def write_keyframes(path: str | Path, keyframes: np.ndarray) -> Path:
    """Write ``gt/keyframes.csv`` sorted by frame, then id."""
    k = np.asarray(keyframes, dtype=np.int64).reshape(-1, 2)
    k = k[np.lexsort((k[:, 1], k[:, 0]))]
    return write_text_atomic(Path(path), _csv(_KEYFRAMES, k.tolist()))


# ---------------------------------------------------------------------- gt/labels.txt
def read_labels(path: str | Path) -> list[str]:
    """``gt/labels.txt``: one label name a line (CVAT's MOT 1.1 label list)."""
    path = Path(path)
    if not path.exists():
        raise MotFormatError(f"{path}: no such file")
    return [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]


def write_labels(path: str | Path, labels: tuple[str, ...] = ("ingredient",)) -> Path:
    """Write ``gt/labels.txt``."""
    return write_text_atomic(Path(path), "".join(f"{name}\n" for name in labels))


# ---------------------------------------------------------------------- det/proposals.csv
_PROPOSALS = ("frame", "left", "top", "width", "height", "score", "orientation")


def read_proposals(path: str | Path) -> Proposals:
    """``det/proposals.csv``."""
    path = Path(path)
    frames, boxes, scores, orient = [], [], [], []
    for ln, (f, l, t, w, h, s, o) in _rows(path, _PROPOSALS):
        frames.append(_int(path, ln, "frame", f, minimum=1))
        box = [_float(path, ln, k, x) for k, x in zip(("left", "top", "width", "height"), (l, t, w, h))]
        if box[2] < 0 or box[3] < 0:
            raise MotFormatError(f"{path}:{ln}: negative box size {w} x {h}")
        boxes.append(box)
        scores.append(_float(path, ln, "score", s))
        orient.append(_orientation(path, ln, o, allow_empty=False))
    return Proposals(np.asarray(frames, dtype=np.int64), np.asarray(boxes, dtype=float).reshape(-1, 4),
                     np.asarray(scores, dtype=float), tuple(orient))


def write_proposals(path: str | Path, proposals: Proposals) -> Path:
    """Write ``det/proposals.csv`` in the given row order (the order of ``det/det.txt``)."""
    rows = [(int(f), *(format_value(x) for x in b), format_value(s), o)
            for f, b, s, o in zip(proposals.frame, proposals.boxes, proposals.scores, proposals.orientation)]
    return write_text_atomic(Path(path), _csv(_PROPOSALS, rows))


# ---------------------------------------------------------------------- results/tracks.csv
_RESULT_TRACKS = ("id", "orientation", "cylinder", "first_frame", "last_frame")


def read_result_tracks(path: str | Path) -> list[ResultTrack]:
    """``results/tracks.csv``."""
    path = Path(path)
    out = []
    for ln, (i, o, c, f0, f1) in _rows(path, _RESULT_TRACKS):
        first = _int(path, ln, "first_frame", f0, minimum=1)
        last = _int(path, ln, "last_frame", f1, minimum=1)
        if last < first:
            raise MotFormatError(f"{path}:{ln}: last_frame {last} before first_frame {first}")
        out.append(ResultTrack(_int(path, ln, "id", i, minimum=1), _orientation(path, ln, o, allow_empty=False),
                               _int(path, ln, "cylinder", c) if c else None, first, last))
    return out


def write_result_tracks(path: str | Path, tracks: list[ResultTrack]) -> Path:
    """Write ``results/tracks.csv`` sorted by id."""
    rows = [(t.id, t.orientation, "" if t.cylinder is None else t.cylinder, t.first_frame, t.last_frame)
            for t in sorted(tracks, key=lambda t: t.id)]
    return write_text_atomic(Path(path), _csv(_RESULT_TRACKS, rows))


# ---------------------------------------------------------------------- results/states.csv
_STATES = ("frame", "id", "state")


def read_states(path: str | Path) -> list[tuple[int, int, str]]:
    """``results/states.csv`` as ``(frame, id, state)`` rows."""
    path = Path(path)
    out = []
    for ln, (f, i, s) in _rows(path, _STATES):
        if s not in STATES:
            raise MotFormatError(f"{path}:{ln}: state {s!r}, expected one of {', '.join(STATES)}")
        out.append((_int(path, ln, "frame", f, minimum=1), _int(path, ln, "id", i, minimum=1), s))
    return out


def write_states(path: str | Path, states: list[tuple[int, int, str]]) -> Path:
    """Write ``results/states.csv`` sorted by frame, then id."""
    return write_text_atomic(Path(path), _csv(_STATES, sorted(states)))
