"""The annotation document: tracks of ingredient boxes over a slice sequence, without Qt.

A track is a cylinder's ingredients across frames. Like CVAT's track mode, a track stores only its
*keyframes*: boxes a person (or an accepted proposal) set, and ``outside`` keyframes where the
track leaves the slices. Every frame between two inside keyframes has a linearly interpolated
box; after an inside keyframe followed by an outside one, the box is held; after an outside
keyframe the track is absent until its next inside keyframe. The last inside keyframe ends the
track unless a later keyframe continues it.

Boxes use the MOT convention of the files: ``(left, top, width, height)`` with ``left = c0 + 1``
for a box whose first pixel column is ``c0`` (0-based).

Edits are command objects (:mod:`slicetrack.annotator.commands`); the document notifies observers
after every change so views never hold state of their own.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from slicetrack.datasets.sidecars import ORIENTATIONS

__all__ = ["Box", "Keyframe", "Track", "Document", "Issue", "keyframe_of", "box_array"]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in MOT pixel convention (1-based left/top, sizes in pixels)."""

    left: float
    top: float
    width: float
    height: float

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.left, self.top, self.width, self.height)

    def moved(self, dx: float, dy: float) -> "Box":
        return Box(self.left + dx, self.top + dy, self.width, self.height)

    @property
    def right(self) -> float:
        return self.left + self.width

    @property
    def bottom(self) -> float:
        return self.top + self.height

    @staticmethod
    def lerp(a: "Box", b: "Box", t: float) -> "Box":
        """Linear interpolation of corners between ``a`` (t = 0) and ``b`` (t = 1)."""
        return Box(*(x + (y - x) * t for x, y in zip(a.as_tuple(), b.as_tuple())))


@dataclass(frozen=True)
class Keyframe:
    """A box set at one frame, or the mark that the track leaves the slices there."""

    box: Box | None
    outside: bool = False
    flag: int = 1
    visibility: float = 1.0

    def __post_init__(self) -> None:
        if not self.outside and self.box is None:
            raise ValueError("an inside keyframe needs a box")


class KeyframeDict(dict):
    """A dict of keyframes by frame that knows when it changed (tracks cache their sorted frames)."""

    version = 0

    def _bump(self) -> None:
        self.version += 1

    def __setitem__(self, key, value) -> None:
        super().__setitem__(key, value)
        self._bump()

    def __delitem__(self, key) -> None:
        super().__delitem__(key)
        self._bump()

    def pop(self, *args):
        self._bump()
        return super().pop(*args)

    def clear(self) -> None:
        super().clear()
        self._bump()

    def update(self, *args, **kwargs) -> None:
        super().update(*args, **kwargs)
        self._bump()

    def setdefault(self, key, default=None):
        self._bump()
        return super().setdefault(key, default)

    def popitem(self):
        self._bump()
        return super().popitem()


@dataclass
class Track:
    """One track: its labels and its keyframes by frame."""

    id: int
    orientation: str = ""
    cylinder_id: int | None = None
    note: str = ""
    keyframes: dict[int, Keyframe] = field(default_factory=KeyframeDict)

    def __post_init__(self) -> None:
        if not isinstance(self.keyframes, KeyframeDict):
            self.keyframes = KeyframeDict(self.keyframes)
        self._cache: tuple[int, int, list[int]] | None = None

    def __setattr__(self, name, value) -> None:
        if name == "keyframes" and not isinstance(value, KeyframeDict):
            value = KeyframeDict(value)
        super().__setattr__(name, value)

    def copy(self) -> "Track":
        return Track(self.id, self.orientation, self.cylinder_id, self.note, KeyframeDict(self.keyframes))

    # ------------------------------------------------------------------ evaluation of the keyframes
    def _sorted(self) -> list[int]:
        key = (id(self.keyframes), self.keyframes.version)
        if self._cache is None or self._cache[:2] != key:
            self._cache = (*key, sorted(self.keyframes))
        return self._cache[2]

    def segments(self) -> list[tuple[int, int]]:
        """The runs of frames with a box, as inclusive ``(first, last)`` pairs, ascending."""
        frames = self._sorted()
        out: list[tuple[int, int]] = []
        for i, f in enumerate(frames):
            if self.keyframes[f].outside:
                continue
            end = frames[i + 1] - 1 if i + 1 < len(frames) else f
            if out and out[-1][1] + 1 == f:
                out[-1] = (out[-1][0], end)
            else:
                out.append((f, end))
        return out

    def box_at(self, frame: int) -> tuple[Box, bool, Keyframe] | None:
        """``(box, is_keyframe, keyframe_it_follows)`` at ``frame``, or None when absent there."""
        frames = self._sorted()
        if not frames or frame < frames[0]:
            return None
        i = bisect_right(frames, frame) - 1
        f0 = frames[i]
        k0 = self.keyframes[f0]
        if k0.outside:
            return None
        if f0 == frame:
            return k0.box, True, k0
        if i + 1 >= len(frames):
            return None                       # past the last keyframe: the track has ended
        f1 = frames[i + 1]
        k1 = self.keyframes[f1]
        if k1.outside:
            return k0.box, False, k0          # held until the track leaves
        return Box.lerp(k0.box, k1.box, (frame - f0) / (f1 - f0)), False, k0

    def span(self) -> tuple[int, int] | None:
        """First and last frame with a box."""
        segs = self.segments()
        return (segs[0][0], segs[-1][1]) if segs else None

    def frames(self) -> list[int]:
        """Every frame with a box, ascending."""
        return [f for a, b in self.segments() for f in range(a, b + 1)]

    def content_key(self) -> int:
        """A hash of the keyframes (frames, boxes, outside marks): equal for equal tracks, whatever
        copies and undo did to the keyframe dict (its ``version`` restarts in a copy)."""
        return hash(tuple((f, None if k.box is None else k.box.as_tuple(), k.outside)
                          for f, k in sorted(self.keyframes.items())))

    def count(self) -> int:
        """Number of frames with a box."""
        return sum(b - a + 1 for a, b in self.segments())


@dataclass(frozen=True)
class Issue:
    """A problem validation found: which track, which frame (or None) and what."""

    track: int
    frame: int | None
    problem: str


class Document:
    """Every track of one sequence.

    Parameters
    ----------
    frames : int
        Frames of the sequence (1-based).
    width, height : int
        Image size, for validation.
    """

    def __init__(self, frames: int, width: int, height: int) -> None:
        self.frames = int(frames)
        self.width = int(width)
        self.height = int(height)
        self.tracks: dict[int, Track] = {}
        self._observers: list[Callable[[str, object], None]] = []
        self.revision = 0

    # ------------------------------------------------------------------ observers
    def subscribe(self, callback: Callable[[str, object], None]) -> None:
        """``callback(what, detail)`` after each change; ``what`` is ``"tracks"`` or ``"boxes"``."""
        self._observers.append(callback)

    def unsubscribe(self, callback: Callable[[str, object], None]) -> None:
        self._observers.remove(callback)

    def subscribed(self, callback: Callable[[str, object], None]) -> bool:
        """Whether ``callback`` is among the observers (a view shown again must not subscribe twice)."""
        return callback in self._observers

    def changed(self, what: str = "boxes", detail: object = None) -> None:
        self.revision += 1
        for cb in list(self._observers):
            cb(what, detail)

    # ------------------------------------------------------------------ queries
    def next_id(self) -> int:
        return max(self.tracks, default=0) + 1

    def track(self, tid: int) -> Track:
        try:
            return self.tracks[tid]
        except KeyError:
            raise KeyError(f"no track {tid}") from None

    def boxes_in(self, frame: int) -> list[tuple[int, Box, bool]]:
        """``(track id, box, is_keyframe)`` of every track present at ``frame``."""
        out = []
        for tid in sorted(self.tracks):
            got = self.tracks[tid].box_at(frame)
            if got is not None:
                out.append((tid, got[0], got[1]))
        return out

    def summary(self) -> list[dict]:
        """One row per track for a track list: id, orientation, first, last, boxes, keyframes."""
        rows = []
        for tid in sorted(self.tracks):
            t = self.tracks[tid]
            span = t.span()
            rows.append({"id": tid, "orientation": t.orientation, "first": span[0] if span else None,
                         "last": span[1] if span else None, "boxes": t.count(),
                         "keyframes": sum(not k.outside for k in t.keyframes.values()),
                         "cylinder_id": t.cylinder_id, "note": t.note})
        return rows

    # ------------------------------------------------------------------ validation
    def validate(self) -> list[Issue]:
        """Boxes outside the image, empty boxes, gaps inside a track, tracks without orientation.

        Only keyframes need checking: an interpolated box is a blend of two inside keyframes, so it
        is inside the image and non-empty whenever they are.
        """
        issues = []
        for tid in sorted(self.tracks):
            t = self.tracks[tid]
            if t.orientation not in ORIENTATIONS:
                issues.append(Issue(tid, None, "no orientation (invariant or variant)"))
            segs = t.segments()
            if not segs:
                issues.append(Issue(tid, None, "no box"))
                continue
            for (_, end), (start, _) in zip(segs[:-1], segs[1:]):
                issues.append(Issue(tid, end + 1, f"gap: the track is absent for frames {end + 1}..{start - 1}"))
            for f in t._sorted():
                k = t.keyframes[f]
                if k.outside:
                    continue
                b = k.box
                if b.width <= 0 or b.height <= 0:
                    issues.append(Issue(tid, f, f"empty box {b.width:g} x {b.height:g}"))
                elif b.left < 1 or b.top < 1 or b.right - 1 > self.width or b.bottom - 1 > self.height:
                    issues.append(Issue(tid, f, "box outside the image"))
            if segs[-1][1] > self.frames or segs[0][0] < 1:
                issues.append(Issue(tid, None, f"frames {segs[0][0]}..{segs[-1][1]} outside 1..{self.frames}"))
        return issues

    # ------------------------------------------------------------------ raw edits (used by commands)
    def _put_track(self, track: Track) -> None:
        self.tracks[track.id] = track

    def _drop_track(self, tid: int) -> Track:
        return self.tracks.pop(tid)

    def _set_keyframe(self, tid: int, frame: int, key: Keyframe | None) -> None:
        t = self.track(tid)
        if key is None:
            t.keyframes.pop(frame, None)
        else:
            t.keyframes[frame] = key

    def relabelled(self, tid: int, **fields) -> Track:
        """A copy of a track with labels changed (orientation, cylinder_id, note)."""
        t = self.track(tid).copy()
        for k, v in fields.items():
            if k == "orientation" and v not in ORIENTATIONS + ("",):
                raise ValueError(f"orientation {v!r}: expected invariant or variant")
            setattr(t, k, v)
        return t


def keyframe_of(box: Box, *, flag: int = 1, visibility: float = 1.0) -> Keyframe:
    """An inside keyframe."""
    return Keyframe(box, False, flag, visibility)


def box_array(boxes: list[Box]) -> np.ndarray:
    """(n, 4) array of boxes."""
    return np.asarray([b.as_tuple() for b in boxes], dtype=float).reshape(-1, 4)

