"""Driving the annotator's command objects from a ``QUndoStack``."""

from __future__ import annotations

from PySide6.QtGui import QUndoCommand

from slicetrack.annotator.commands import Command
from slicetrack.annotator.model import Document

__all__ = ["QtCommand"]


class QtCommand(QUndoCommand):
    """A ``QUndoCommand`` around a Qt-free :class:`Command`."""

    def __init__(self, doc: Document, command: Command) -> None:
        super().__init__(command.text)
        self.doc, self.command = doc, command

    def redo(self) -> None:
        self.command.redo(self.doc)

    def undo(self) -> None:
        self.command.undo(self.doc)
