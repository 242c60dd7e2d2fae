"""Undoable edits of a :class:`~slicetrack.annotator.model.Document`.

Each command captures what it changes on its first ``redo`` and restores exactly that on ``undo``,
so any sequence of commands can be undone and redone (the app drives them from a ``QUndoStack``
through a thin adapter; :class:`UndoStack` drives them without Qt). Commands keep whole copies of
the tracks they touch: tracks are small and this keeps every undo exact.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from slicetrack.annotator.model import Box, Document, Keyframe, Track, keyframe_of

__all__ = ["Command", "AddBox", "SetBox", "DeleteOnFrame", "EndTrackHere", "DeleteTrack", "MergeTracks",
           "SplitTrack", "Relabel", "ToggleKeyframe", "AcceptProposals", "ReplaceTracks", "UndoStack"]


class Command:
    """Base: subclasses implement :meth:`apply`; undo restores the tracks ``apply`` touched."""

    text = "edit"

    def __init__(self) -> None:
        self._before: dict[int, Track | None] | None = None
        self._after: dict[int, Track | None] | None = None
        self._created: list[int] = []   # ids a command makes up on its first redo

    track_id: int | None = None

    def touched(self, doc: Document) -> list[int]:
        """Ids of the tracks the command changes (by default its one track)."""
        return [self.track_id]

    def _new_track_id(self, doc: Document) -> list[int]:
        """For commands that may make a track: claim an id on the first redo when none was given."""
        if self.track_id is None:
            self.track_id = doc.next_id()
            self._created = [self.track_id]
        return [self.track_id]

    def apply(self, doc: Document) -> None:  # pragma: no cover - every subclass overrides
        raise NotImplementedError

    def redo(self, doc: Document) -> None:
        if self._after is None:
            ids = self.touched(doc)
            self._before = {i: (doc.tracks[i].copy() if i in doc.tracks else None) for i in ids}
            self.apply(doc)
            ids = set(ids) | set(self._created)
            self._after = {i: (doc.tracks[i].copy() if i in doc.tracks else None) for i in ids}
            for i in ids:
                self._before.setdefault(i, None)
        else:
            self._restore(doc, self._after)
        doc.changed("tracks")

    def undo(self, doc: Document) -> None:
        assert self._before is not None, "undo before redo"
        self._restore(doc, self._before)
        doc.changed("tracks")

    @staticmethod
    def _restore(doc: Document, state: dict[int, Track | None]) -> None:
        for tid, track in state.items():
            if track is None:
                doc.tracks.pop(tid, None)
            else:
                doc.tracks[tid] = track.copy()


class _OnFrame(Command):
    """A command on one track at one frame."""

    def __init__(self, track: int, frame: int) -> None:
        super().__init__()
        self.track_id, self.frame = track, frame


class AddBox(Command):
    """Draw a box at a frame: a keyframe of ``track`` or, when ``track`` is None, a new track."""

    text = "draw box"

    def __init__(self, frame: int, box: Box, *, track: int | None = None, orientation: str = "") -> None:
        super().__init__()
        self.frame, self.box, self.track_id, self.orientation = frame, box, track, orientation

    def touched(self, doc):
        return self._new_track_id(doc)

    def apply(self, doc):
        if self.track_id not in doc.tracks:
            doc.tracks[self.track_id] = Track(self.track_id, self.orientation)
        doc.track(self.track_id).keyframes[self.frame] = keyframe_of(self.box)


class SetBox(Command):
    """Move or resize a track's box at a frame: it becomes a keyframe there."""

    text = "move box"

    def __init__(self, track: int, frame: int, box: Box) -> None:
        super().__init__()
        self.track_id, self.frame, self.box = track, frame, box

    def apply(self, doc):
        t = doc.track(self.track_id)
        old = t.keyframes.get(self.frame)
        flag, vis = (old.flag, old.visibility) if old is not None and not old.outside else (1, 1.0)
        t.keyframes[self.frame] = keyframe_of(self.box, flag=flag, visibility=vis)


class DeleteOnFrame(_OnFrame):
    """Remove a track's box on one frame only: it leaves there and comes back on the next frame."""

    text = "delete box on frame"

    def apply(self, doc):
        t = doc.track(self.track_id)
        after = t.box_at(self.frame + 1)
        t.keyframes[self.frame] = Keyframe(None, outside=True)
        if after is not None and (self.frame + 1) not in t.keyframes:
            t.keyframes[self.frame + 1] = keyframe_of(after[0])
        if all(k.outside for k in t.keyframes.values()):
            doc.tracks.pop(self.track_id)


class EndTrackHere(_OnFrame):
    """End a track at a frame: no box after it."""

    text = "end track"

    def apply(self, doc):
        t = doc.track(self.track_id)
        here = t.box_at(self.frame)
        for f in [f for f in t.keyframes if f > self.frame]:
            del t.keyframes[f]
        if here is not None:
            t.keyframes[self.frame] = keyframe_of(here[0], flag=here[2].flag, visibility=here[2].visibility)


class DeleteTrack(Command):
    """Delete a whole track."""

    text = "delete track"

    def __init__(self, track: int) -> None:
        super().__init__()
        self.track_id = track

    def apply(self, doc):
        doc.tracks.pop(self.track_id)


class MergeTracks(Command):
    """Merge ``other`` into ``track``: its keyframes join (``track``'s win where both have one)."""

    text = "merge tracks"

    def __init__(self, track: int, other: int) -> None:
        super().__init__()
        if track == other:
            raise ValueError("cannot merge a track with itself")
        self.track_id, self.other = track, other

    def touched(self, doc):
        return [self.track_id, self.other]

    def apply(self, doc):
        keep, gone = doc.track(self.track_id), doc.tracks.pop(self.other)
        span_keep, span_gone = keep.span(), gone.span()
        # the earlier track's last box must not be held into the later one: close the gap between
        for f, k in gone.keyframes.items():
            keep.keyframes.setdefault(f, k)
        if span_keep and span_gone:
            first, second = sorted([span_keep, span_gone])
            gap = range(first[1] + 1, second[0])
            if len(gap):
                keep.keyframes.setdefault(gap[0], Keyframe(None, outside=True))
        if not keep.orientation:
            keep.orientation = gone.orientation
        if keep.cylinder_id is None:
            keep.cylinder_id = gone.cylinder_id


class SplitTrack(_OnFrame):
    """Split a track at a frame: that frame and the later ones go to a new track."""

    text = "split track"

    def __init__(self, track: int, frame: int) -> None:
        super().__init__(track, frame)
        self.new_id: int | None = None

    def touched(self, doc):
        self.new_id = doc.next_id()
        self._created = [self.new_id]
        return [self.track_id]

    def apply(self, doc):
        t = doc.track(self.track_id)
        here = t.box_at(self.frame)
        before = t.box_at(self.frame - 1)
        new = Track(self.new_id, t.orientation, t.cylinder_id, t.note)
        for f in [f for f in t.keyframes if f >= self.frame]:
            new.keyframes[f] = t.keyframes.pop(f)
        if here is not None and self.frame not in new.keyframes:
            new.keyframes[self.frame] = keyframe_of(here[0])
        if before is not None and (self.frame - 1) not in t.keyframes:
            t.keyframes[self.frame - 1] = keyframe_of(before[0])
        doc.tracks[self.new_id] = new


class Relabel(Command):
    """Change a track's orientation, cylinder id or note."""

    text = "relabel"

    def __init__(self, track: int, **fields) -> None:
        super().__init__()
        self.track_id, self.fields = track, fields

    def apply(self, doc):
        doc.tracks[self.track_id] = doc.relabelled(self.track_id, **self.fields)


class ToggleKeyframe(_OnFrame):
    """Make the interpolated box at a frame a keyframe, or a keyframe interpolated again."""

    text = "toggle keyframe"

    def apply(self, doc):
        t = doc.track(self.track_id)
        got = t.box_at(self.frame)
        if got is None:
            return
        box, is_key, _ = got
        inside = sorted(f for f, k in t.keyframes.items() if not k.outside)
        if is_key:
            if len(inside) > 1 and self.frame not in (inside[0], inside[-1]):
                del t.keyframes[self.frame]      # the ends of a track stay keyframes
        else:
            t.keyframes[self.frame] = keyframe_of(box)


class AcceptProposals(Command):
    """Accept boxes (from the template tracker or an imported file) as keyframes of a track."""

    text = "accept proposals"

    def __init__(self, track: int | None, boxes: dict[int, Box], *, orientation: str = "") -> None:
        super().__init__()
        self.track_id, self.boxes, self.orientation = track, dict(boxes), orientation

    def touched(self, doc):
        return self._new_track_id(doc)

    def apply(self, doc):
        if self.track_id not in doc.tracks:
            doc.tracks[self.track_id] = Track(self.track_id, self.orientation)
        t = doc.track(self.track_id)
        for f, b in self.boxes.items():
            t.keyframes[f] = keyframe_of(b)


class ReplaceTracks(Command):
    """Replace every track by those of another document (an import)."""

    text = "import tracks"

    def __init__(self, tracks: list[Track]) -> None:
        super().__init__()
        self.new = {t.id: t.copy() for t in tracks}

    def touched(self, doc):
        self._created = list(self.new)
        return list(doc.tracks)

    def apply(self, doc):
        doc.tracks.clear()
        doc.tracks.update({i: t.copy() for i, t in self.new.items()})


@dataclass
class UndoStack:
    """A plain undo stack for a document (the app uses ``QUndoStack`` instead)."""

    doc: Document
    done: list[Command] = field(default_factory=list)
    undone: list[Command] = field(default_factory=list)

    def push(self, cmd: Command) -> Command:
        cmd.redo(self.doc)
        self.done.append(cmd)
        self.undone.clear()
        return cmd

    def undo(self) -> bool:
        if not self.done:
            return False
        cmd = self.done.pop()
        cmd.undo(self.doc)
        self.undone.append(cmd)
        return True

    def redo(self) -> bool:
        if not self.undone:
            return False
        cmd = self.undone.pop()
        cmd.redo(self.doc)
        self.done.append(cmd)
        return True
