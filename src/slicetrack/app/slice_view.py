"""The slice view: one frame with its boxes; zoom at the cursor, pan, draw, move and resize boxes.

Scene coordinates are image pixels with (0, 0) at the top-left corner of the first pixel, so a MOT
box ``(left, top, width, height)`` is the scene rectangle ``(left - 1, top - 1, width, height)``.
The view shows what it is given and reports what the user did (signals); it keeps no annotation
state of its own.
"""

from __future__ import annotations

import cv2
import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QPainter, QPen, QPixmap
from PySide6.QtWidgets import QGraphicsItem, QGraphicsPixmapItem, QGraphicsRectItem, QGraphicsScene, \
    QGraphicsSimpleTextItem, QGraphicsView

from slicetrack.annotator.model import Box
from slicetrack.app.qt_util import to_qimage, track_colour

__all__ = ["SliceView", "BoxItem", "box_to_rect", "rect_to_box"]

HANDLE_PX = 7  # screen pixels within which a corner grabs for resizing


def box_to_rect(box: Box) -> QRectF:
    return QRectF(box.left - 1.0, box.top - 1.0, box.width, box.height)


def rect_to_box(rect: QRectF) -> Box:
    r = rect.normalized()
    return Box(r.left() + 1.0, r.top() + 1.0, r.width(), r.height())


class BoxItem(QGraphicsRectItem):
    """One track's box: solid when a keyframe, dashed when interpolated, dotted for a proposal."""

    def __init__(self, view: "SliceView", track: int, box: Box, *, keyframe: bool, selected: bool,
                 proposal: bool = False, imported: bool = False, label: str | None = None,
                 colour: QColor | None = None) -> None:
        super().__init__(box_to_rect(box))
        self.view, self.track, self.keyframe, self.proposal = view, track, keyframe, proposal or imported
        self.imported = imported
        if colour is None:
            colour = QColor(255, 255, 255) if proposal else (QColor(255, 190, 60) if imported else track_colour(track))
        proposal = proposal or imported
        pen = QPen(colour, 3 if selected else 1.5)
        pen.setCosmetic(True)
        pen.setStyle(Qt.PenStyle.DotLine if proposal else
                     (Qt.PenStyle.SolidLine if keyframe else Qt.PenStyle.DashLine))
        self.setPen(pen)
        if selected:
            fill = QColor(colour)
            fill.setAlpha(40)
            self.setBrush(QBrush(fill))
        self.setAcceptHoverEvents(True)
        self._drag: tuple[str, QPointF, QRectF] | None = None
        if label is None:
            label = ("proposal " if proposal else "") + str(track) if track else "new"
        label = QGraphicsSimpleTextItem(label, self)
        label.setBrush(QBrush(colour))
        label.setFlag(QGraphicsItem.GraphicsItemFlag.ItemIgnoresTransformations)
        label.setPos(self.rect().topLeft())
        self.label = label

    def _corner_at(self, pos: QPointF) -> str | None:
        tol = HANDLE_PX / max(self.view.transform().m11(), 1e-6)
        r = self.rect()
        for name, p in (("tl", r.topLeft()), ("tr", r.topRight()), ("bl", r.bottomLeft()), ("br", r.bottomRight())):
            if abs(pos.x() - p.x()) <= tol and abs(pos.y() - p.y()) <= tol:
                return name
        return None

    def hoverMoveEvent(self, event) -> None:
        corner = self._corner_at(event.pos())
        cursor = {"tl": Qt.CursorShape.SizeFDiagCursor, "br": Qt.CursorShape.SizeFDiagCursor,
                  "tr": Qt.CursorShape.SizeBDiagCursor, "bl": Qt.CursorShape.SizeBDiagCursor}.get(
            corner, Qt.CursorShape.SizeAllCursor)
        self.setCursor(cursor)

    def mousePressEvent(self, event) -> None:
        if event.button() == Qt.MouseButton.LeftButton and self.imported:
            self.view.importedClicked.emit(self.track)
            event.accept()
            return
        if event.button() != Qt.MouseButton.LeftButton or self.proposal:
            event.ignore()
            return
        self.view.boxClicked.emit(self.track)
        self._drag = (self._corner_at(event.pos()) or "move", event.scenePos(), QRectF(self.rect()))
        event.accept()

    def mouseMoveEvent(self, event) -> None:
        if self._drag is not None:
            self._drag_to(event.scenePos())

    def _drag_to(self, pos: QPointF) -> None:
        mode, start, rect = self._drag
        d = pos - start
        r = QRectF(rect)
        if mode == "move":
            r.translate(d)
        else:
            if "l" in mode:
                r.setLeft(rect.left() + d.x())
            if "r" in mode:
                r.setRight(rect.right() + d.x())
            if "t" in mode:
                r.setTop(rect.top() + d.y())
            if "b" in mode:
                r.setBottom(rect.bottom() + d.y())
        self.setRect(r.normalized())
        self.label.setPos(self.rect().topLeft())

    def mouseReleaseEvent(self, event) -> None:
        if self._drag is None:
            return
        self._drag_to(event.scenePos())     # the release position decides, whatever moves were seen
        _, _, before = self._drag
        self._drag = None
        if self.rect() != before:
            self.view.boxEdited.emit(self.track, rect_to_box(self.view.snap(self.rect())))


class SliceView(QGraphicsView):
    """Shows a frame and its boxes.

    Signals
    -------
    boxDrawn(object)
        A new box (:class:`Box`) drawn in draw mode.
    boxEdited(int, object)
        A track's box moved or resized to a :class:`Box`.
    boxClicked(int)
        A track's box was clicked (select it).
    backgroundClicked()
    cursorMoved(float, float)
        Scene position of the cursor (image pixels).
    zoomChanged()
        The zoom now wants images at another pooling (:meth:`pool_factor`).
    """

    boxDrawn = Signal(object)
    boxEdited = Signal(int, object)
    boxClicked = Signal(int)
    importedClicked = Signal(int)
    backgroundClicked = Signal()
    cursorMoved = Signal(float, float)
    zoomChanged = Signal()

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.setScene(QGraphicsScene(self))
        self.setTransformationAnchor(QGraphicsView.ViewportAnchor.AnchorUnderMouse)
        self.setResizeAnchor(QGraphicsView.ViewportAnchor.AnchorViewCenter)
        self.setRenderHint(QPainter.RenderHint.Antialiasing, False)
        self.setBackgroundBrush(QBrush(QColor(20, 20, 24)))
        self.setMouseTracking(True)
        self._pixmap = QGraphicsPixmapItem()
        self._pixmap.setTransformationMode(Qt.TransformationMode.FastTransformation)
        self.scene().addItem(self._pixmap)
        self._boxes: list[BoxItem] = []
        self._size = (1, 1)
        self._pool = 0
        self.draw_mode = False
        self._rubber: QGraphicsRectItem | None = None
        self._rubber_start: QPointF | None = None
        self._pan: QPointF | None = None
        self.user_zoomed = False   # until the user zooms, the frame follows the window's size

    # ------------------------------------------------------------------ content
    def pool_factor(self) -> int:
        """How many image pixels per screen pixel (and side) the current zoom shows: the max-pooling
        factor images should be given at."""
        scale = self.transform().m11()
        return max(1, int(np.floor(1.0 / scale))) if scale > 0 else 1

    def set_image(self, image: np.ndarray, *, size: tuple[int, int], pooled: int = 1,
                  previous: np.ndarray | None = None, following: np.ndarray | None = None,
                  gain: float = 1.0) -> None:
        """Show a frame.

        Parameters
        ----------
        image : (h', w') uint8
            The frame, max-pooled by ``pooled``.
        size : (int, int)
            Width and height of the full-resolution frame (the scene's size).
        pooled : int
        previous, following : arrays like ``image``, optional
            Faint red and blue overlays of the neighbouring slices.
        gain : float
            Contrast.
        """
        w, h = size
        self._size = (w, h)
        self.scene().setSceneRect(QRectF(-20, -20, w + 40, h + 40))
        if not self.user_zoomed:
            self.fitInView(QRectF(0, 0, w, h), Qt.AspectRatioMode.KeepAspectRatio)
        cur = image if gain == 1.0 else cv2.convertScaleAbs(image, alpha=gain)
        if previous is not None or following is not None:
            faint = lambda x: (cv2.convertScaleAbs(x, alpha=0.45 * gain) if x is not None  # noqa: E731
                               else np.zeros_like(cur))
            shown = cv2.merge([cv2.max(cur, faint(previous)), cur, cv2.max(cur, faint(following))])
        else:
            shown = cur
        self._pixmap.setPixmap(QPixmap.fromImage(to_qimage(shown)))
        self._pixmap.setScale(pooled)
        self._pool = pooled

    def _zoom_changed(self) -> None:
        if self.pool_factor() != self._pool:
            self.zoomChanged.emit()

    def _frame_rect(self) -> QRectF:
        return QRectF(0, 0, *self._size)

    def fit(self) -> None:
        """Fit the whole frame in the window (and keep it fitted as the window resizes)."""
        self.user_zoomed = False
        self.fitInView(self._frame_rect(), Qt.AspectRatioMode.KeepAspectRatio)
        self._zoom_changed()

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        if not self.user_zoomed:
            self.fitInView(self._frame_rect(), Qt.AspectRatioMode.KeepAspectRatio)
            self._zoom_changed()

    def set_boxes(self, boxes: list[tuple[int, Box, bool]], *, selected: int | None,
                  proposals: list[tuple[int, Box]] = (),
                  imported: list[tuple[int, Box, float]] = (), imported_selected: int | None = None,
                  styles: dict[int, tuple[QColor, str]] | None = None,
                  extra: list[tuple[Box, QColor, str]] = ()) -> None:
        """Replace the boxes drawn: ``(track, box, is_keyframe)``, ``(track, box)`` tracker proposals and
        ``(group, box, score)`` imported proposals; ``styles`` gives tracks another colour and label
        (review colours them by MDP state, status or truth); ``extra`` boxes are only shown
        (review's missed truth cylinders)."""
        styles = styles or {}
        for item in self._boxes:
            self.scene().removeItem(item)
        self._boxes = []
        for tid, box, key in boxes:
            colour, label = styles.get(tid, (None, None))
            item = BoxItem(self, tid, box, keyframe=key, selected=tid == selected, colour=colour, label=label)
            item.setZValue(2 if tid == selected else 1)
            self.scene().addItem(item)
            self._boxes.append(item)
        for tid, box in proposals:
            item = BoxItem(self, tid or 0, box, keyframe=False, selected=False, proposal=True)
            item.setZValue(3)
            self.scene().addItem(item)
            self._boxes.append(item)
        for group, box, score in imported:
            item = BoxItem(self, group, box, keyframe=False, selected=group == imported_selected, imported=True,
                           label=f"{group}: {score:.2f}")
            item.setZValue(2.5)
            self.scene().addItem(item)
            self._boxes.append(item)

        for box, colour, label in extra:
            item = BoxItem(self, 0, box, keyframe=False, selected=False, proposal=True, colour=colour, label=label)
            item.setZValue(0.5)
            self.scene().addItem(item)
            self._boxes.append(item)

    def box_items(self) -> list[BoxItem]:
        return list(self._boxes)

    def snap(self, rect: QRectF) -> QRectF:
        """A rectangle snapped to whole pixels (boxes count pixels)."""
        r = rect.normalized()
        x0, y0 = round(r.left()), round(r.top())
        x1, y1 = max(x0 + 1, round(r.right())), max(y0 + 1, round(r.bottom()))
        return QRectF(x0, y0, x1 - x0, y1 - y0)

    # ------------------------------------------------------------------ zoom and pan
    def wheelEvent(self, event) -> None:
        factor = 1.25 ** (event.angleDelta().y() / 120.0)
        scale = self.transform().m11() * factor
        if 0.02 < scale < 80:
            self.user_zoomed = True
            self.scale(factor, factor)
            self._zoom_changed()

    def zoom(self, factor: float) -> None:
        self.user_zoomed = True
        self.scale(factor, factor)
        self._zoom_changed()

    # ------------------------------------------------------------------ mouse
    def mousePressEvent(self, event) -> None:
        if event.button() in (Qt.MouseButton.MiddleButton, Qt.MouseButton.RightButton):
            self._pan = event.position()
            self.setCursor(Qt.CursorShape.ClosedHandCursor)
            return
        item = self.itemAt(event.position().toPoint())
        on_box = isinstance(item, BoxItem) or isinstance(getattr(item, "parentItem", lambda: None)(), BoxItem)
        if event.button() == Qt.MouseButton.LeftButton and self.draw_mode and not on_box:
            self._rubber_start = self.mapToScene(event.position().toPoint())
            self._rubber = QGraphicsRectItem(QRectF(self._rubber_start, self._rubber_start))
            pen = QPen(QColor(255, 255, 0), 1.5, Qt.PenStyle.DashLine)
            pen.setCosmetic(True)
            self._rubber.setPen(pen)
            self.scene().addItem(self._rubber)
            return
        if event.button() == Qt.MouseButton.LeftButton and not on_box:
            self.backgroundClicked.emit()
        super().mousePressEvent(event)

    def mouseMoveEvent(self, event) -> None:
        p = self.mapToScene(event.position().toPoint())
        self.cursorMoved.emit(p.x(), p.y())
        if self._pan is not None:
            d = event.position() - self._pan
            self._pan = event.position()
            self.horizontalScrollBar().setValue(self.horizontalScrollBar().value() - int(d.x()))
            self.verticalScrollBar().setValue(self.verticalScrollBar().value() - int(d.y()))
            return
        if self._rubber is not None:
            self._rubber.setRect(QRectF(self._rubber_start, p).normalized())
            return
        super().mouseMoveEvent(event)

    def mouseReleaseEvent(self, event) -> None:
        if self._pan is not None and event.button() in (Qt.MouseButton.MiddleButton, Qt.MouseButton.RightButton):
            self._pan = None
            self.unsetCursor()
            return
        if self._rubber is not None:
            end = self.mapToScene(event.position().toPoint())
            rect = self.snap(QRectF(self._rubber_start, end))
            self.scene().removeItem(self._rubber)
            self._rubber = None
            if rect.width() >= 2 and rect.height() >= 2:
                self.boxDrawn.emit(rect_to_box(rect))
            return
        super().mouseReleaseEvent(event)
