"""The sortable table of detected cylinders under review: a Qt view of the Qt-free :class:`Review`."""

from __future__ import annotations

from PySide6.QtCore import QAbstractTableModel, QModelIndex, QSortFilterProxyModel, Qt, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import QAbstractItemView, QHeaderView, QTableView, QVBoxLayout, QWidget

from slicetrack.annotator.review import Review

__all__ = ["CylinderTableModel", "QtCylinderTable", "STATUS_COLOURS", "TRUTH_COLOURS", "COLUMNS"]

#: (key of Review.rows(), header)
COLUMNS = [("id", "id"), ("status", "status"), ("radius", "radius m"), ("length", "length m"),
           ("orientation", "orientation"), ("points", "points"), ("score", "score"), ("truth", "truth")]
STATUS_COLOURS = {"pending": QColor(150, 170, 200), "accepted": QColor(90, 210, 110), "rejected": QColor(230, 80, 70)}
TRUTH_COLOURS = {"true": QColor(90, 210, 110), "false": QColor(230, 80, 70), "missed": QColor(255, 200, 40)}


class CylinderTableModel(QAbstractTableModel):
    """Rows of :meth:`Review.rows`; refreshed from the review's notifications."""

    def __init__(self, review: Review, parent=None) -> None:
        super().__init__(parent)
        self.review = review
        self._rows = review.rows()
        review.subscribe(self._on_review)

    def _on_review(self, what: str, cid: int | None) -> None:
        if what == "selection":
            return
        if what == "status" and cid is not None and len(self._rows) == len(self.review.entries):
            r = next((k for k, row in enumerate(self._rows) if row["id"] == cid), None)
            if r is not None:
                self._rows[r] = next(row for row in self.review.rows() if row["id"] == cid)
                self.dataChanged.emit(self.index(r, 0), self.index(r, len(COLUMNS) - 1))
                return
        self.beginResetModel()
        self._rows = self.review.rows()
        self.endResetModel()

    def rowCount(self, parent=QModelIndex()) -> int:
        return 0 if parent.isValid() else len(self._rows)

    def columnCount(self, parent=QModelIndex()) -> int:
        return 0 if parent.isValid() else len(COLUMNS)

    def headerData(self, section, orientation, role=Qt.ItemDataRole.DisplayRole):
        if role == Qt.ItemDataRole.DisplayRole and orientation == Qt.Orientation.Horizontal:
            return COLUMNS[section][1]
        return None

    def cylinder_at(self, row: int) -> int:
        return int(self._rows[row]["id"])

    def row_of(self, cid: int) -> int | None:
        return next((k for k, row in enumerate(self._rows) if row["id"] == cid), None)

    def data(self, index, role=Qt.ItemDataRole.DisplayRole):
        if not index.isValid():
            return None
        row = self._rows[index.row()]
        key = COLUMNS[index.column()][0]
        value = row[key]
        if role == Qt.ItemDataRole.DisplayRole:
            if key in ("radius", "length"):
                return f"{value:.3f}"
            if key == "score":
                return f"{value:.2f}"
            if key == "status" and row["corrected"]:
                return f"{value} (corrected)"
            return "" if value is None else str(value)
        if role == Qt.ItemDataRole.UserRole:          # the sort key
            return -1 if value is None else value
        if role == Qt.ItemDataRole.ForegroundRole:
            if key == "status":
                return STATUS_COLOURS[value]
            if key == "truth" and value is not None:
                return TRUTH_COLOURS[value]
        if role == Qt.ItemDataRole.TextAlignmentRole and key not in ("status", "orientation", "truth"):
            return int(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        return None


class QtCylinderTable(QWidget):
    """The table; clicking a row selects the cylinder in the review (and so in every view).

    Signals
    -------
    cylinderActivated(int)
        The user picked a cylinder in the table.
    """

    cylinderActivated = Signal(int)

    def __init__(self, review: Review, parent=None) -> None:
        super().__init__(parent)
        self.model_ = CylinderTableModel(review, self)
        self.proxy = QSortFilterProxyModel(self)
        self.proxy.setSourceModel(self.model_)
        self.proxy.setSortRole(Qt.ItemDataRole.UserRole)
        self.view = QTableView(self)
        self.view.setModel(self.proxy)
        self.view.setSortingEnabled(True)
        self.view.sortByColumn(0, Qt.SortOrder.AscendingOrder)
        self.view.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.view.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.view.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.view.verticalHeader().setVisible(False)
        self.view.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        self.view.setFocusPolicy(Qt.FocusPolicy.ClickFocus)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.view)
        self._quiet = False
        self.view.selectionModel().currentRowChanged.connect(self._on_current)

    def _on_current(self, current, previous) -> None:
        if self._quiet or not current.isValid():
            return
        self.cylinderActivated.emit(self.model_.cylinder_at(self.proxy.mapToSource(current).row()))

    def row_of(self, cid: int) -> int | None:
        """The row (in the sorted view) showing cylinder ``cid``."""
        r = self.model_.row_of(cid)
        return None if r is None else self.proxy.mapFromSource(self.model_.index(r, 0)).row()

    def cylinder_at(self, view_row: int) -> int:
        """The cylinder shown at a row of the sorted view."""
        return self.model_.cylinder_at(self.proxy.mapToSource(self.proxy.index(view_row, 0)).row())

    def ordered_ids(self) -> list[int]:
        """Cylinder ids in the table's current (sorted) order."""
        return [self.cylinder_at(r) for r in range(self.proxy.rowCount())]

    def show_selected(self, cid: int | None) -> None:
        """Select the row of ``cid`` without emitting :attr:`cylinderActivated`."""
        self._quiet = True
        try:
            r = None if cid is None else self.row_of(cid)
            if r is None:
                self.view.clearSelection()
            else:
                idx = self.proxy.index(r, 0)
                self.view.selectionModel().setCurrentIndex(
                    idx, self.view.selectionModel().SelectionFlag.ClearAndSelect
                    | self.view.selectionModel().SelectionFlag.Rows)
                self.view.scrollTo(idx)
        finally:
            self._quiet = False
