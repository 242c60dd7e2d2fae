"""The track list: a table over the document's tracks (id, orientation, first and last frame, boxes)."""

from __future__ import annotations

from PySide6.QtCore import QAbstractTableModel, QModelIndex, Qt, Signal
from PySide6.QtGui import QBrush
from PySide6.QtWidgets import QAbstractItemView, QHeaderView, QTableView

from slicetrack.annotator.model import Document
from slicetrack.app.qt_util import track_colour

__all__ = ["TrackTableModel", "QtTrackList"]

_COLUMNS = (("id", "Track"), ("orientation", "Orientation"), ("first", "First"), ("last", "Last"),
            ("boxes", "Boxes"), ("keyframes", "Keys"), ("cylinder_id", "Cylinder"), ("note", "Note"))


class TrackTableModel(QAbstractTableModel):
    """A read-only table model that follows a :class:`Document`."""

    def __init__(self, doc: Document, parent=None) -> None:
        super().__init__(parent)
        self.doc = doc
        self._rows = doc.summary()
        doc.subscribe(self._on_change)

    def set_document(self, doc: Document) -> None:
        """Follow another document (and stop following the previous one)."""
        old = getattr(self, "doc", None)
        if old is not None and old is not doc and old.subscribed(self._on_change):
            old.unsubscribe(self._on_change)
        self.beginResetModel()
        self.doc = doc
        self._rows = doc.summary()
        self.endResetModel()
        if not doc.subscribed(self._on_change):
            doc.subscribe(self._on_change)

    def _on_change(self, what: str, detail: object) -> None:
        rows = self.doc.summary()
        if [r["id"] for r in rows] == [r["id"] for r in self._rows]:
            self._rows = rows          # same tracks: repaint, no reset (the view keeps its state)
            if rows:
                self.dataChanged.emit(self.index(0, 0), self.index(len(rows) - 1, len(_COLUMNS) - 1))
            return
        self.beginResetModel()
        self._rows = rows
        self.endResetModel()

    def rowCount(self, parent=QModelIndex()) -> int:
        return 0 if parent.isValid() else len(self._rows)

    def columnCount(self, parent=QModelIndex()) -> int:
        return len(_COLUMNS)

    def headerData(self, section, orientation, role=Qt.ItemDataRole.DisplayRole):
        if role == Qt.ItemDataRole.DisplayRole and orientation == Qt.Orientation.Horizontal:
            return _COLUMNS[section][1]
        return None

    def data(self, index, role=Qt.ItemDataRole.DisplayRole):
        row = self._rows[index.row()]
        key = _COLUMNS[index.column()][0]
        if role == Qt.ItemDataRole.DisplayRole:
            value = row[key]
            if key == "orientation" and not value:
                return "?"
            return "" if value is None else str(value)
        if role == Qt.ItemDataRole.ForegroundRole and key == "id":
            return QBrush(track_colour(row["id"]))
        if role == Qt.ItemDataRole.ToolTipRole and key == "orientation" and not row[key]:
            return "press I (invariant) or V (variant)"
        return None

    def track_at(self, row: int) -> int:
        return self._rows[row]["id"]

    def row_of(self, track: int) -> int | None:
        for k, r in enumerate(self._rows):
            if r["id"] == track:
                return k
        return None


class QtTrackList(QTableView):
    """The table of tracks; selecting a row selects the track (``trackActivated``)."""

    trackActivated = Signal(int)

    def __init__(self, doc: Document, parent=None) -> None:
        super().__init__(parent)
        self.model_ = TrackTableModel(doc, self)
        self.setModel(self.model_)
        self.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.verticalHeader().setVisible(False)
        # sized once to the contents: resizing to contents on every change would read every row
        self.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Interactive)
        self.horizontalHeader().setStretchLastSection(True)
        self.model_.modelReset.connect(self.resizeColumnsToContents)
        self.setFocusPolicy(Qt.FocusPolicy.NoFocus)   # keys belong to the slice view
        self.clicked.connect(lambda index: self.trackActivated.emit(self.model_.track_at(index.row())))

    def show_selected(self, track: int | None) -> None:
        row = None if track is None else self.model_.row_of(track)
        if row is None:
            self.clearSelection()
        else:
            self.selectRow(row)
