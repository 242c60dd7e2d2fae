"""What the annotation window is looking at, without Qt: the frame, the selection, the proposals.

Widgets observe a :class:`Session` the way they observe the document, so no state lives only in a
widget and the whole interaction can be driven and checked without a screen.
"""

from __future__ import annotations

from collections.abc import Callable

from slicetrack.annotator.model import Box, Document

__all__ = ["Session"]


class Session:
    """The current frame and selection over a document, and pending template-tracker proposals.

    Parameters
    ----------
    doc : Document
    """

    def __init__(self, doc: Document) -> None:
        self.doc = doc
        self.frame = 1
        self.selected: int | None = None
        self.previous_selected: int | None = None
        #: proposals waiting for accept or reject: track id (None: a new track) and boxes by frame
        self.proposal_track: int | None = None
        self.proposals: dict[int, Box] = {}
        #: boxes imported from another file (ImportedBoxes) and the group picked among them
        self.imported = None
        self.imported_selected: int | None = None
        self._observers: list[Callable[[str], None]] = []

    def subscribe(self, callback: Callable[[str], None]) -> None:
        """``callback(what)`` with ``what`` in ``"frame"``, ``"selection"``, ``"proposals"``."""
        self._observers.append(callback)

    def _emit(self, what: str) -> None:
        for cb in list(self._observers):
            cb(what)

    def go_to(self, frame: int) -> int:
        """Move to ``frame`` (clamped to the sequence); returns the frame shown."""
        frame = int(min(max(1, frame), self.doc.frames))
        if frame != self.frame:
            self.frame = frame
            self._emit("frame")
        return frame

    def step(self, delta: int) -> int:
        return self.go_to(self.frame + delta)

    def select(self, track: int | None) -> None:
        if track is not None and track not in self.doc.tracks:
            track = None
        if track != self.selected:
            if self.selected is not None:
                self.previous_selected = self.selected
            self.selected = track
            self._emit("selection")

    def selected_box(self) -> Box | None:
        """The selected track's box at the current frame."""
        if self.selected is None or self.selected not in self.doc.tracks:
            return None
        got = self.doc.tracks[self.selected].box_at(self.frame)
        return None if got is None else got[0]

    def propose(self, track: int | None, boxes: dict[int, Box]) -> None:
        self.proposal_track = track
        self.proposals = dict(boxes)
        self._emit("proposals")

    def set_imported(self, imported) -> None:
        self.imported = imported
        self.imported_selected = None
        self._emit("proposals")

    def pick_imported(self, group: int | None) -> None:
        self.imported_selected = group
        self._emit("proposals")

    def clear_proposals(self) -> None:
        if self.proposals:
            self.proposals = {}
            self.proposal_track = None
            self._emit("proposals")
