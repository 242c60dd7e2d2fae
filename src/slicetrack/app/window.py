"""The annotation window: walk a slice sequence, draw and label ingredient tracks, save MOT gt.

It composes the slice view, the track list and the frame controls around Qt-free models (the
annotation :class:`Document`, the :class:`Session`) and wires the detector's LK template tracker to
the document as proposals the user accepts or rejects.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QEvent, QObject, QSettings, Qt, QTimer
from PySide6.QtGui import QAction, QKeySequence, QUndoStack
from PySide6.QtWidgets import (QCheckBox, QDialog, QDockWidget, QFileDialog, QLabel, QMainWindow, QSlider, QSpinBox,
                               QTextBrowser, QToolBar, QVBoxLayout)

from slicetrack.annotator import commands as cmd
from slicetrack.annotator.model import Box, Document
from slicetrack.annotator.session import Session
from slicetrack.annotator.storage import autosave, autosave_path, load_document, read_autosave, save_document
from slicetrack.app.frames import FrameCache
from slicetrack.app.slice_view import SliceView
from slicetrack.app.track_list import QtTrackList
from slicetrack.app.undo import QtCommand
from slicetrack.app.workers import Job, run_job
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.detection.template_tracker import TemplateTracker
from slicetrack.errors import SlicetrackError
from slicetrack.slicing.mapping import SliceMapping

__all__ = ["AnnotationWindow", "SHORTCUTS"]

#: (keys, what they do) for the help dialog; the actions below use the same keys.
SHORTCUTS = [
    ("A / D, Left / Right", "previous / next frame (arrows nudge the selected box instead)"),
    ("PageUp / PageDown", "10 frames back / forward"),
    ("Home / End", "first / last frame"),
    ("W", "draw mode: drag a box (a keyframe of the selected track if it has none here, else a new track)"),
    ("click the background", "deselect (the next box drawn starts a new track)"),
    ("drag a box / its corners", "move / resize (the box becomes a keyframe)"),
    ("K", "toggle keyframe of the selected track here"),
    ("I / V", "orientation of the selected track: invariant / variant"),
    ("Delete", "delete the selected box on this frame only"),
    ("Shift+Delete", "delete the selected track"),
    ("E", "end the selected track here"),
    ("X", "split the selected track here"),
    ("Ctrl+M", "merge the selected track into the one selected before"),
    ("F / Shift+F", "propagate the selected box forward / backward (LK template tracking)"),
    ("Enter / Esc", "accept / reject the propagated proposals"),
    ("Ctrl+Z / Ctrl+Shift+Z", "undo / redo"),
    ("Ctrl+S", "save gt/ (autosave runs every 20 s)"),
    ("wheel, right or middle drag", "zoom at the cursor, pan"),
    ("0", "fit the frame in the window"),
    ("O", "overlay of the previous (red) and next (blue) slices"),
    ("F1", "this help"),
]


class _ArrowFilter(QObject):
    """Arrow keys on the view go to the window (QGraphicsView would scroll with them)."""

    def __init__(self, window: "AnnotationWindow") -> None:
        super().__init__(window)
        self.window = window

    def eventFilter(self, obj, event) -> bool:
        if event.type() == QEvent.Type.KeyPress and event.key() in (
                Qt.Key.Key_Left, Qt.Key.Key_Right, Qt.Key.Key_Up, Qt.Key.Key_Down):
            self.window.arrow(event.key(), event.modifiers())
            return True
        return False


class AnnotationWindow(QMainWindow):
    """The window; ``open_sequence`` loads a sequence folder into it."""

    AUTOSAVE_MS = 20_000

    def __init__(self, path: str | Path | None = None, *, settings: QSettings | None = None) -> None:
        super().__init__()
        self.settings = settings or QSettings("slicetrack", "slicetrack")
        self.setWindowTitle("slicetrack annotate")
        self.folder: SequenceFolder | None = None
        self.mapping: SliceMapping | None = None
        self.cache: FrameCache | None = None
        self.doc = Document(1, 1, 1)
        self.session = Session(self.doc)
        self.undo_stack = QUndoStack(self)
        self.tracker = TemplateTracker()
        self.job: Job | None = None
        self._saved_revision = 0
        self._autosaved_revision = 0
        self.overlay = False
        self.gain = 1.0

        self.view = SliceView(self)
        self.setCentralWidget(self.view)
        self.view.installEventFilter(_ArrowFilter(self))
        self.view.boxDrawn.connect(self._on_box_drawn)
        self.view.boxEdited.connect(self._on_box_edited)
        self.view.boxClicked.connect(self.session_select)
        self.view.backgroundClicked.connect(lambda: self.session_select(None))
        self.view.cursorMoved.connect(self._on_cursor)

        self.track_list = QtTrackList(self.doc, self)
        dock = QDockWidget("Tracks", self)
        dock.setObjectName("tracks")
        dock.setWidget(self.track_list)
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, dock)
        self.track_list.trackActivated.connect(self._on_track_activated)

        self._build_toolbar()
        self._build_actions()
        self._build_status()
        self._validate_timer = QTimer(self)
        self._validate_timer.setSingleShot(True)
        self._validate_timer.setInterval(300)
        self._validate_timer.timeout.connect(self._show_issues)
        self._autosave_timer = QTimer(self)
        self._autosave_timer.timeout.connect(self.autosave_now)
        self._autosave_timer.start(self.AUTOSAVE_MS)
        geometry = self.settings.value("window/geometry")
        if geometry is not None:
            self.restoreGeometry(geometry)
            self.restoreState(self.settings.value("window/state"))
        else:
            self.resize(1400, 900)
        if path is not None:
            self.open_sequence(path)

    # ------------------------------------------------------------------ construction
    def _build_toolbar(self) -> None:
        bar = QToolBar("Frames", self)
        bar.setObjectName("frames")
        self.addToolBar(bar)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setMinimum(1)
        self.slider.setMinimumWidth(300)
        self.slider.valueChanged.connect(lambda v: self.session.go_to(v))
        self.spin = QSpinBox()
        self.spin.setMinimum(1)
        self.spin.valueChanged.connect(lambda v: self.session.go_to(v))
        self.spin.setFocusPolicy(Qt.FocusPolicy.ClickFocus)
        bar.addWidget(QLabel(" frame "))
        bar.addWidget(self.spin)
        bar.addWidget(self.slider)
        bar.addSeparator()
        bar.addWidget(QLabel(" contrast "))
        self.contrast = QSlider(Qt.Orientation.Horizontal)
        self.contrast.setRange(10, 80)
        self.contrast.setValue(10)
        self.contrast.setMaximumWidth(140)
        self.contrast.valueChanged.connect(self._on_contrast)
        bar.addWidget(self.contrast)
        self.overlay_box = QCheckBox("overlay prev/next")
        self.overlay_box.toggled.connect(self._on_overlay)
        bar.addWidget(self.overlay_box)
        self.draw_box = QCheckBox("draw (W)")
        self.draw_box.toggled.connect(self._on_draw_mode)
        bar.addWidget(self.draw_box)
        for w in (self.contrast, self.overlay_box, self.draw_box, self.slider):
            w.setFocusPolicy(Qt.FocusPolicy.NoFocus)

    def _action(self, menu, text: str, keys, slot, *, checkable: bool = False) -> QAction:
        a = QAction(text, self)
        if keys:
            a.setShortcuts([QKeySequence(k) for k in (keys if isinstance(keys, (list, tuple)) else [keys])])
            a.setShortcutContext(Qt.ShortcutContext.WindowShortcut)
        a.setCheckable(checkable)
        a.triggered.connect(slot)
        menu.addAction(a)
        self.addAction(a)
        return a

    def _build_actions(self) -> None:
        m = self.menuBar()
        f = m.addMenu("&File")
        self._action(f, "Open sequence…", QKeySequence.StandardKey.Open, self._ask_open)
        self.recent_menu = f.addMenu("Recent")
        self._refresh_recent()
        self._action(f, "Save", QKeySequence.StandardKey.Save, self.save)
        f.addSeparator()
        self._action(f, "Quit", QKeySequence.StandardKey.Quit, self.close)
        e = m.addMenu("&Edit")
        undo = self.undo_stack.createUndoAction(self, "Undo")
        undo.setShortcut(QKeySequence("Ctrl+Z"))
        redo = self.undo_stack.createRedoAction(self, "Redo")
        redo.setShortcuts([QKeySequence("Ctrl+Shift+Z"), QKeySequence("Ctrl+Y")])
        for a in (undo, redo):
            e.addAction(a)
            self.addAction(a)
        e.addSeparator()
        self._action(e, "Toggle keyframe", "K", self.toggle_keyframe)
        self._action(e, "Invariant", "I", lambda: self.set_orientation("invariant"))
        self._action(e, "Variant", "V", lambda: self.set_orientation("variant"))
        self._action(e, "Delete box on this frame", "Delete", self.delete_on_frame)
        self._action(e, "Delete track", "Shift+Delete", self.delete_track)
        self._action(e, "End track here", "E", self.end_track)
        self._action(e, "Split track here", "X", self.split_track)
        self._action(e, "Merge into previously selected track", "Ctrl+M", self.merge_tracks)
        t = m.addMenu("&Track")
        self._action(t, "Propagate forward", "F", lambda: self.propagate(1))
        self._action(t, "Propagate backward", "Shift+F", lambda: self.propagate(-1))
        self._action(t, "Accept proposals", ["Return", "Enter"], self.accept_proposals)
        self._action(t, "Reject proposals", "Escape", self.reject_proposals)
        v = m.addMenu("&View")
        self._action(v, "Previous frame", "A", lambda: self.session.step(-1))
        self._action(v, "Next frame", "D", lambda: self.session.step(1))
        self._action(v, "Back 10 frames", "PgUp", lambda: self.session.step(-10))
        self._action(v, "Forward 10 frames", "PgDown", lambda: self.session.step(10))
        self._action(v, "First frame", "Home", lambda: self.session.go_to(1))
        self._action(v, "Last frame", "End", lambda: self.session.go_to(self.doc.frames))
        self._action(v, "Draw mode", "W", lambda: self.draw_box.toggle())
        self._action(v, "Overlay previous/next", "O", lambda: self.overlay_box.toggle())
        self._action(v, "Fit frame", "0", self.view.fit)
        self._action(v, "Zoom in", "+", lambda: self.view.zoom(1.25))
        self._action(v, "Zoom out", "-", lambda: self.view.zoom(0.8))
        h = m.addMenu("&Help")
        self._action(h, "Shortcuts", "F1", self.show_help)

    def _build_status(self) -> None:
        self.status_frame = QLabel()
        self.status_cursor = QLabel()
        self.status_issues = QLabel()
        sb = self.statusBar()
        sb.addWidget(self.status_frame)
        sb.addWidget(self.status_cursor, 1)
        sb.addPermanentWidget(self.status_issues)

    # ------------------------------------------------------------------ opening and saving
    def _ask_open(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Open a sequence folder", str(self.settings.value(
            "last_dir", str(Path.home()))))
        if path:
            self.open_sequence(path)

    def _refresh_recent(self) -> None:
        self.recent_menu.clear()
        for p in self.settings.value("recent", [], type=list) or []:
            a = self.recent_menu.addAction(p)
            a.triggered.connect(lambda checked=False, p=p: self.open_sequence(p))

    def open_sequence(self, path: str | Path) -> None:
        """Open a sequence folder (its gt, or the autosave of unsaved work when there is one)."""
        folder = SequenceFolder(path)
        if self.cache is not None:
            self.cache.close()
        self.folder = folder
        try:
            self.mapping = SliceMapping.from_json(folder.slices_json())
        except SlicetrackError:
            self.mapping = None
        self.cache = FrameCache(folder)
        doc = load_document(folder)
        note = ""
        recovered = read_autosave(folder)
        if recovered is not None:
            doc, note = recovered, "recovered unsaved work from the autosave"
        self._set_document(doc)
        self._saved_revision = -1 if note else self.doc.revision
        self.slider.setMaximum(doc.frames)
        self.spin.setMaximum(doc.frames)
        self.session.go_to(1)
        self.view.user_zoomed = False
        self._refresh()
        recent = [str(Path(path).resolve())] + [p for p in (self.settings.value("recent", [], type=list) or [])
                                                 if p != str(Path(path).resolve())]
        self.settings.setValue("recent", recent[:10])
        self.settings.setValue("last_dir", str(Path(path).resolve().parent))
        self._refresh_recent()
        self._update_title()
        if note:
            self.statusBar().showMessage(note, 10_000)

    def _set_document(self, doc: Document) -> None:
        self.doc = doc
        self.session = Session(doc)
        self.undo_stack.clear()
        doc.subscribe(lambda what, detail: self._refresh())
        doc.subscribe(lambda what, detail: self._update_title())
        self.session.subscribe(self._on_session)
        self.track_list.model_.set_document(doc)

    @property
    def dirty(self) -> bool:
        return self.doc.revision != self._saved_revision

    def _update_title(self) -> None:
        name = self.folder.path.name if self.folder else "no sequence"
        self.setWindowTitle(f"slicetrack annotate - {name}{' *' if self.dirty else ''}")

    def save(self) -> None:
        if self.folder is None:
            return
        save_document(self.doc, self.folder)
        self._saved_revision = self._autosaved_revision = self.doc.revision
        issues = self.doc.validate()
        self.statusBar().showMessage(f"saved {self.folder.path / 'gt'}"
                                     + (f"; {len(issues)} problems (see the right of the status bar)" if issues
                                        else ""), 6000)
        self._update_title()

    def autosave_now(self) -> None:
        if self.folder is not None and self.dirty and self.doc.revision != self._autosaved_revision:
            autosave(self.doc, self.folder)
            self._autosaved_revision = self.doc.revision

    def closeEvent(self, event) -> None:
        self.autosave_now()
        if self.folder is not None and not self.dirty:
            autosave_path(self.folder).unlink(missing_ok=True)
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("window/state", self.saveState())
        if self.cache is not None:
            self.cache.close()
        super().closeEvent(event)

    # ------------------------------------------------------------------ drawing the frame
    def _on_session(self, what: str) -> None:
        if what == "frame":
            for w in (self.slider, self.spin):
                w.blockSignals(True)
                w.setValue(self.session.frame)
                w.blockSignals(False)
        if what == "selection":
            self.track_list.show_selected(self.session.selected)
        self._refresh()

    def composite(self, frame: int) -> np.ndarray:
        """What the view shows for a frame: the slice (with contrast), over a faint previous (red) and
        next (blue) slice when the overlay is on."""
        img = self.cache.get(frame)
        cur = np.clip(img.astype(np.float32) * self.gain, 0, 255).astype(np.uint8)
        if not self.overlay:
            return cur
        prev = self.cache.get(frame - 1) if frame > 1 else np.zeros_like(img)
        nxt = self.cache.get(frame + 1) if frame < self.doc.frames else np.zeros_like(img)
        faint = lambda x: (np.clip(x.astype(np.float32) * self.gain, 0, 255) * 0.45).astype(np.uint8)  # noqa
        return np.stack([np.maximum(cur, faint(prev)), cur, np.maximum(cur, faint(nxt))], axis=-1)

    def _refresh(self) -> None:
        if self.folder is None:
            return
        f = self.session.frame
        self.view.set_image(self.composite(f))
        props = [(self.session.proposal_track or 0, self.session.proposals[f])] if f in self.session.proposals \
            else []
        self.view.set_boxes(self.doc.boxes_in(f), selected=self.session.selected, proposals=props)
        height = ""
        if self.mapping is not None:
            height = f"  c = {float(self.mapping.frame_c(f)):.3f} m"
        self.status_frame.setText(f"frame {f} / {self.doc.frames}{height}   ")
        self._validate_timer.start()   # debounced: validation walks every box

    def _show_issues(self) -> None:
        issues = self.doc.validate()
        self.status_issues.setText(f"{len(self.doc.tracks)} tracks, {len(issues)} problems" if issues else
                                   f"{len(self.doc.tracks)} tracks")
        self.status_issues.setToolTip("\n".join(f"track {i.track}"
                                                + (f" frame {i.frame}" if i.frame else "") + f": {i.problem}"
                                                for i in issues[:30]))

    def _on_cursor(self, x: float, y: float) -> None:
        col, row = int(np.floor(x)), int(np.floor(y))
        text = f"pixel ({col}, {row})"
        if self.mapping is not None:
            p = self.mapping.pixel_to_world(x, y, self.session.frame)
            text += f"   world ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m"
        self.status_cursor.setText(text)

    def _on_contrast(self, value: int) -> None:
        self.gain = value / 10.0
        self._refresh()

    def _on_overlay(self, on: bool) -> None:
        self.overlay = on
        self._refresh()

    def _on_draw_mode(self, on: bool) -> None:
        self.view.draw_mode = on
        self.view.setCursor(Qt.CursorShape.CrossCursor if on else Qt.CursorShape.ArrowCursor)

    def show_help(self) -> None:
        dlg = QDialog(self)
        dlg.setWindowTitle("Shortcuts")
        text = QTextBrowser(dlg)
        text.setHtml("<table cellpadding=4>" + "".join(f"<tr><td><b>{k}</b></td><td>{v}</td></tr>"
                                                      for k, v in SHORTCUTS) + "</table>")
        lay = QVBoxLayout(dlg)
        lay.addWidget(text)
        dlg.resize(620, 560)
        dlg.show()
        self.help_dialog = dlg

    # ------------------------------------------------------------------ editing
    def push(self, command: cmd.Command) -> None:
        self.undo_stack.push(QtCommand(self.doc, command))

    def session_select(self, track: int | None) -> None:
        self.session.select(track)

    def _on_track_activated(self, track: int) -> None:
        self.session.select(track)
        span = self.doc.tracks[track].span()
        if span and not span[0] <= self.session.frame <= span[1]:
            self.session.go_to(span[0])

    def _on_box_drawn(self, box: Box) -> None:
        # a box drawn while a track is selected that has no box here extends that track
        t = self._selected()
        extend = t is not None and self.doc.tracks[t].box_at(self.session.frame) is None
        command = cmd.AddBox(self.session.frame, box, track=t if extend else None)
        self.push(command)
        self.session.select(command.track_id)
        self.draw_box.setChecked(False)

    def _on_box_edited(self, track: int, box: Box) -> None:
        self.push(cmd.SetBox(track, self.session.frame, box))
        self.session.select(track)

    def _selected(self) -> int | None:
        t = self.session.selected
        return t if t in self.doc.tracks else None

    def toggle_keyframe(self) -> None:
        if (t := self._selected()) is not None:
            self.push(cmd.ToggleKeyframe(t, self.session.frame))

    def set_orientation(self, orientation: str) -> None:
        if (t := self._selected()) is not None:
            self.push(cmd.Relabel(t, orientation=orientation))

    def delete_on_frame(self) -> None:
        if (t := self._selected()) is not None and self.doc.tracks[t].box_at(self.session.frame) is not None:
            self.push(cmd.DeleteOnFrame(t, self.session.frame))

    def delete_track(self) -> None:
        if (t := self._selected()) is not None:
            self.push(cmd.DeleteTrack(t))
            self.session.select(None)

    def end_track(self) -> None:
        if (t := self._selected()) is not None:
            self.push(cmd.EndTrackHere(t, self.session.frame))

    def split_track(self) -> None:
        if (t := self._selected()) is not None:
            c = cmd.SplitTrack(t, self.session.frame)
            self.push(c)
            self.session.select(c.new_id)

    def merge_tracks(self) -> None:
        t, other = self._selected(), self.session.previous_selected
        if t is not None and other is not None and other in self.doc.tracks and other != t:
            self.push(cmd.MergeTracks(other, t))
            self.session.select(other)

    def arrow(self, key, modifiers) -> None:
        """Arrows nudge the selected box (Shift: by 10 px); with nothing selected they change frames."""
        box = self.session.selected_box()
        step = 10 if modifiers & Qt.KeyboardModifier.ShiftModifier else 1
        if box is None:
            if key in (Qt.Key.Key_Left, Qt.Key.Key_Right):
                self.session.step(-1 if key == Qt.Key.Key_Left else 1)
            return
        dx = {Qt.Key.Key_Left: -step, Qt.Key.Key_Right: step}.get(key, 0)
        dy = {Qt.Key.Key_Up: -step, Qt.Key.Key_Down: step}.get(key, 0)
        self.push(cmd.SetBox(self.session.selected, self.session.frame, box.moved(dx, dy)))

    # ------------------------------------------------------------------ template tracking
    def propagate(self, direction: int) -> None:
        """Follow the selected box with the LK template tracker; the result becomes proposals."""
        box = self.session.selected_box()
        if box is None or self.folder is None or (self.job is not None and not self.job.done.is_set()):
            return
        track, start = self.session.selected, self.session.frame
        last = self.doc.frames if direction > 0 else 1
        cache = self.cache

        def work(progress, should_stop):
            boxes, reason = self.tracker.propagate(cache.get, box.as_tuple(), start, direction=direction, last=last,
                                                   should_stop=should_stop)
            return boxes, reason

        self.job = Job(work)
        self.job.signals.finished.connect(lambda result: self._on_propagated(track, result))
        self.job.signals.failed.connect(lambda msg: self.statusBar().showMessage(f"propagation failed: {msg}"))
        self.statusBar().showMessage("propagating…")
        run_job(self.job)

    def _on_propagated(self, track: int, result) -> None:
        boxes, reason = result
        self.session.propose(track, {f: Box(*b) for f, b in boxes})
        self.statusBar().showMessage(f"{len(boxes)} proposals ({reason}); Enter accepts, Esc rejects", 10_000)

    def accept_proposals(self) -> None:
        if self.session.proposals:
            self.push(cmd.AcceptProposals(self.session.proposal_track, self.session.proposals))
            self.session.clear_proposals()

    def reject_proposals(self) -> None:
        self.session.clear_proposals()
        self.draw_box.setChecked(False)
