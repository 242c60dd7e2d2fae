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
from PySide6.QtWidgets import (QCheckBox, QDialog, QDockWidget, QFileDialog, QLabel, QMainWindow, QMessageBox,
                               QSlider, QSpinBox, QTextBrowser, QToolBar, QVBoxLayout)

from slicetrack.annotator import commands as cmd
from slicetrack.annotator.model import Box, Document
from slicetrack.annotator.session import Session
from slicetrack.annotator.storage import autosave, autosave_path, load_document, read_autosave, save_document
from slicetrack.annotator.interchange import export_cvat_zip, export_mot_folder, import_mot, load_imported
from slicetrack.app.frames import FrameCache
from slicetrack.app.slice_dialog import SliceDialog, start_slicing
from slicetrack.app.slice_view import SliceView
from slicetrack.app.track_list import QtTrackList
from slicetrack.app.undo import QtCommand
from slicetrack.app.workers import Job, run_job
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.detection.template_tracker import TemplateTracker
from slicetrack.errors import SlicetrackError
from slicetrack.slicing.mapping import SliceMapping
from slicetrack.slicing.params import SliceParams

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
    ("3", "the 3D view: cloud, slice plane, tracks; P over a point jumps to its slice"),
    ("O", "overlay of the previous (red) and next (blue) slices"),
    ("Ctrl+R", "review a detection output (slicetrack detect's folder)"),
    ("Y / N / U", "review: accept / reject the selected cylinder (then the next pending one) / back to pending"),
    ("] / [", "review: next / previous cylinder in the table's order"),
    ("R", "review: recover the selected track's cylinder again (done by itself after an edit)"),
    ("Ctrl+T", "review: load a truth (scene.json or a reviewed cylinders.json) to colour true, false, missed"),
    ("Ctrl+D", "detect cylinders in a cloud, then review them (Run menu: synthesise and train too)"),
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
        self.view3d = None
        self._3d_timer = QTimer(self)
        self._3d_timer.setSingleShot(True)
        self._3d_timer.setInterval(150)
        self._3d_timer.timeout.connect(self._update_3d)
        self._saved_revision = 0
        self._autosaved_revision = 0
        self.overlay = False
        self.gain = 1.0
        #: review mode (app.review.ReviewMode) when a detection output is open, else None
        self.review = None

        self.view = SliceView(self)
        self.setCentralWidget(self.view)
        self.view.installEventFilter(_ArrowFilter(self))
        self.view.boxDrawn.connect(self._on_box_drawn)
        self.view.boxEdited.connect(self._on_box_edited)
        self.view.boxClicked.connect(self.session_select)
        self.view.importedClicked.connect(lambda g: self.session.pick_imported(g))
        self.view.backgroundClicked.connect(lambda: self.session_select(None))
        self.view.cursorMoved.connect(self._on_cursor)
        self.view.zoomChanged.connect(self._refresh)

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
        self._action(f, "Open point cloud (slice it)…", "Ctrl+Shift+O", self._ask_open_cloud)
        self._action(f, "Open detection output for review…", "Ctrl+R", self._ask_open_review)
        self.recent_menu = f.addMenu("Recent")
        self._refresh_recent()
        self._action(f, "Save", QKeySequence.StandardKey.Save, self.save)
        f.addSeparator()
        self._action(f, "Import MOT ground truth…", None, self._ask_import_gt)
        self._action(f, "Import proposals (det.txt or a tracker's result)…", None, self._ask_import_proposals)
        self._action(f, "Export MOT sequence (TrackEval, py-motmetrics)…", None, self._ask_export_mot)
        self._action(f, "Export CVAT MOT 1.1 zip…", None, self._ask_export_cvat)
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
        self._action(v, "3D view", "3", self.show_3d)
        self._action(v, "Zoom in", "+", lambda: self.view.zoom(1.25))
        self._action(v, "Zoom out", "-", lambda: self.view.zoom(0.8))
        r = m.addMenu("&Run")
        self._action(r, "Synthesise patches, a plant or a sequence…", None, lambda: self.show_run_dialog("synth"))
        self._action(r, "Train the detector or the tracker…", None, lambda: self.show_run_dialog("train"))
        self._action(r, "Detect cylinders in a cloud (then review)…", "Ctrl+D", lambda: self.show_run_dialog("detect"))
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

    def _ask_open_review(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Open a `slicetrack detect` output folder", str(
            self.settings.value("last_dir", str(Path.home()))))
        if path:
            try:
                self.open_review(path)
            except SlicetrackError as exc:
                QMessageBox.warning(self, "Review", str(exc))

    def open_review(self, out: str | Path, *, truth: str | Path | None = None) -> "AnnotationWindow":
        """Review a detection output: in this window when it holds no review yet, else in a new one.

        Returns the window that shows it.
        """
        from slicetrack.app.review import open_review

        window = self
        if self.review is not None:
            window = AnnotationWindow(settings=self.settings)
            self._others = [*getattr(self, "_others", []), window]
            window.show()
        open_review(window, out, truth=truth)
        self.settings.setValue("last_dir", str(Path(out).resolve().parent))
        return window

    def show_run_dialog(self, kind: str):
        """Open the synthesise, train or detect dialog (non-modal; its job runs on a worker thread).
        A finished detection opens in review; returns the dialog."""
        from slicetrack.app.run_dialogs import DetectDialog, SynthDialog, TrainDialog

        base = str(self.settings.value("last_dir", str(Path.home())))
        if kind == "synth":
            dlg = SynthDialog(self, base_dir=base)
        elif kind == "train":
            dlg = TrainDialog(self, base_dir=base)
        elif kind == "detect":
            dlg = DetectDialog(None, self)
            dlg.outputReady.connect(lambda out: self.open_review(out))
        else:
            raise ValueError(f"run dialog {kind!r}: expected synth, train or detect")
        self._run_dialogs = [*getattr(self, "_run_dialogs", []), dlg]
        dlg.show()
        return dlg

    def _refresh_recent(self) -> None:
        self.recent_menu.clear()
        for p in self.settings.value("recent", [], type=list) or []:
            a = self.recent_menu.addAction(p)
            a.triggered.connect(lambda checked=False, p=p: self.open_sequence(p))

    def open_sequence(self, path: str | Path, *, document: Document | None = None) -> None:
        """Open a sequence folder (its gt, or the autosave of unsaved work when there is one).

        With ``document`` (review mode: the tracker's tracks of a detection output), that document is
        shown instead and nothing is read from ``gt/``.
        """
        folder = SequenceFolder(path)
        if self.cache is not None:
            self.cache.close()
        self.folder = folder
        try:
            self.mapping = SliceMapping.from_json(folder.slices_json())
        except SlicetrackError:
            self.mapping = None
        self.cache = FrameCache(folder)
        note = ""
        if document is not None:
            doc = document
        else:
            doc = load_document(folder)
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
        if document is not None:
            self._update_title()
            return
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
        old = getattr(self, "_doc_callbacks", None)
        if old is not None:                    # a document shown again (review) must not pile up observers
            for d, cb in old:
                if d.subscribed(cb):
                    d.unsubscribe(cb)
        callbacks = (lambda what, detail: self._refresh_boxes(), lambda what, detail: self._update_title())
        for cb in callbacks:
            doc.subscribe(cb)
        self._doc_callbacks = [(doc, cb) for cb in callbacks]
        self.session.subscribe(self._on_session)
        self.track_list.model_.set_document(doc)

    @property
    def dirty(self) -> bool:
        return self.doc.revision != self._saved_revision

    def _update_title(self) -> None:
        if self.review is not None:
            self.setWindowTitle(self.review.title())
            return
        name = self.folder.path.name if self.folder else "no sequence"
        self.setWindowTitle(f"slicetrack annotate - {name}{' *' if self.dirty else ''}")

    def save(self) -> None:
        if self.review is not None:
            self.review.save()
            return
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
        if self.review is not None:
            self.review.autosave()
            return
        if self.folder is not None and self.dirty and self.doc.revision != self._autosaved_revision:
            autosave(self.doc, self.folder)
            self._autosaved_revision = self.doc.revision

    def closeEvent(self, event) -> None:
        self.autosave_now()
        if self.folder is not None and not self.dirty and self.review is None:
            autosave_path(self.folder).unlink(missing_ok=True)
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("window/state", self.saveState())
        if self.cache is not None:
            self.cache.close()
        if self.view3d is not None:
            self.view3d.close_plotter()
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
            if self.review is not None:
                self.review.track_selected(self.session.selected)
        if what == "frame":
            self._refresh()
        else:
            self._refresh_boxes()

    def _refresh(self) -> None:
        """Redraw the frame and its boxes (frame, contrast or overlay changed)."""
        if self.folder is None:
            return
        f = self.session.frame
        k = self.view.pool_factor()
        img = self.cache.get(f, k)
        prev = nxt = None
        if self.overlay:
            prev = self.cache.get(f - 1, k) if f > 1 else None
            nxt = self.cache.get(f + 1, k) if f < self.doc.frames else None
        self.view.set_image(img, size=(self.folder.info.width, self.folder.info.height), pooled=k, previous=prev,
                            following=nxt, gain=self.gain)
        if self.view.pool_factor() != k:       # the first image fitted the view to the window: redo once
            self._refresh()
            return
        height = f"  c = {float(self.mapping.frame_c(f)):.3f} m" if self.mapping is not None else ""
        self.status_frame.setText(f"frame {f} / {self.doc.frames}{height}   ")
        self._refresh_boxes()

    def _refresh_boxes(self) -> None:
        """Redraw the boxes only (the document, the selection or the proposals changed)."""
        if self.folder is None:
            return
        f = self.session.frame
        props = [(self.session.proposal_track or 0, self.session.proposals[f])] if f in self.session.proposals \
            else []
        imported = self.session.imported.in_frame(f) if self.session.imported is not None else []
        styles = self.review.box_styles(f) if self.review is not None else None
        extra = self.review.extra_boxes(f) if self.review is not None else ()
        self.view.set_boxes(self.doc.boxes_in(f), selected=self.session.selected, proposals=props,
                            imported=imported, imported_selected=self.session.imported_selected, styles=styles,
                            extra=extra)
        if self.view3d is not None and self.mapping is not None:
            self._3d_timer.start()
        self._validate_timer.start()   # debounced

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
        """Enter: the tracker's proposals, else the picked imported box (or its whole result track)."""
        if self.session.proposals:
            self.push(cmd.AcceptProposals(self.session.proposal_track, self.session.proposals))
            self.session.clear_proposals()
        elif self.session.imported is not None and self.session.imported_selected is not None:
            imp, group = self.session.imported, self.session.imported_selected
            boxes = imp.group(group)
            c = cmd.AcceptProposals(None, boxes)
            self.push(c)
            imp.remove_group(group)
            self.session.pick_imported(None)
            self.session.select(c.track_id)

    def reject_proposals(self) -> None:
        """Esc: drop the tracker's proposals, else the picked imported box (or result track)."""
        if self.session.proposals:
            self.session.clear_proposals()
        elif self.session.imported is not None and self.session.imported_selected is not None:
            self.session.imported.remove_group(self.session.imported_selected)
            self.session.pick_imported(None)
        self.draw_box.setChecked(False)

    # ------------------------------------------------------------------ clouds, imports, exports
    def _ask_open_cloud(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open a point cloud", str(self.settings.value(
            "last_dir", str(Path.home()))), "Point clouds (*.ply *.pcd *.las *.laz *.e57 *.xyz *.txt *.csv *.pts *.npy)")
        if path:
            self.ask_slice_cloud(Path(path))

    def ask_slice_cloud(self, cloud: Path) -> None:
        """The slicing dialog for a cloud, then slicing on a worker thread, then the sequence opens."""
        dlg = SliceDialog(Path(cloud), self)
        if dlg.exec():
            self.open_cloud(Path(cloud), Path(dlg.output.text()), dlg.params())

    def open_cloud(self, cloud: Path, out: Path, params: SliceParams) -> Job:
        """Slice a cloud on a worker thread (with a cancellable progress dialog), then open it."""
        return start_slicing(self, Path(cloud), Path(out), params, self.open_sequence)

    def _ask_import_gt(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Import MOT ground truth", "", "MOT files (*.txt)")
        if path:
            self.import_gt(path)

    def import_gt(self, path: str | Path) -> None:
        """Replace the tracks by those of a MOT gt or result file (undoable)."""
        other = import_mot(path, frames=self.doc.frames, width=self.doc.width, height=self.doc.height)
        self.push(cmd.ReplaceTracks(list(other.tracks.values())))
        self.statusBar().showMessage(f"imported {len(other.tracks)} tracks from {path}", 8000)

    def _ask_import_proposals(self) -> None:
        start = str(self.folder.path / "det") if self.folder else ""
        path, _ = QFileDialog.getOpenFileName(self, "Import proposals", start, "MOT files (*.txt)")
        if path:
            self.import_proposals(path)

    def import_proposals(self, path: str | Path) -> None:
        """Show a det.txt or a tracker's result as proposals: click one, Enter accepts, Esc rejects."""
        imp = load_imported(path)
        self.session.set_imported(imp)
        kind = "result tracks" if imp.is_tracks else "detections"
        self.statusBar().showMessage(f"{len(imp)} {kind} from {path}: click one, Enter accepts, Esc rejects", 10_000)

    def _ask_export_mot(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Export into folder")
        if path:
            self.export_mot(path)

    def export_mot(self, out: str | Path) -> Path:
        name = self.folder.info.name if self.folder else "sequence"
        rate = self.folder.info.frame_rate if self.folder else 10
        return export_mot_folder(self.doc, out, name=name, frame_rate=rate)

    def _ask_export_cvat(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Export CVAT MOT 1.1 zip", "gt.zip", "Zip (*.zip)")
        if path:
            self.export_cvat(path)

    def export_cvat(self, path: str | Path) -> Path:
        return export_cvat_zip(self.doc, path)

    # ------------------------------------------------------------------ 3D
    def show_3d(self) -> None:
        """Open the 3D dock: the cloud (read on a worker thread), the slice plane, the tracks."""
        if self.review is not None:
            self.review.show_3d()
            return
        if self.view3d is not None or self.mapping is None:
            return
        self.add_3d_dock().pointPicked.connect(self._on_picked_3d)
        source = Path(self.mapping.source.get("path", ""))
        if source.is_file():
            def work(progress, should_stop):
                from slicetrack.datasets.clouds import open_cloud

                return open_cloud(source).read_xyz().absolute()

            self._cloud_job = Job(work)
            self._cloud_job.signals.finished.connect(lambda xyz: (self.view3d.set_cloud(xyz), self._update_3d()))
            self._cloud_job.signals.failed.connect(lambda m: self.statusBar().showMessage(f"3D: {m}", 8000))
            run_job(self._cloud_job)
        self._update_3d()

    def add_3d_dock(self):
        """Create the 3D view in a dock on the right (``self.view3d``, ``self.dock3d``); returns the view."""
        from slicetrack.app.view3d import View3D

        self.view3d = View3D(self)
        dock = QDockWidget("3D", self)
        dock.setObjectName("view3d")
        dock.setWidget(self.view3d)
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, dock)
        self.dock3d = dock
        return self.view3d

    def _update_3d(self) -> None:
        if self.view3d is None or self.mapping is None:
            return
        if self.review is not None:
            self.review.update_3d()
            return
        self.view3d.set_plane(self.mapping, self.session.frame)
        self.view3d.set_tracks(self.doc, self.mapping)
        self.view3d.render()

    def _on_picked_3d(self, x: float, y: float, z: float) -> None:
        abc = self.mapping.world_to_abc(np.array([[x, y, z]]))
        frame = int(np.clip(np.rint((abc[0, 2] - self.mapping.c_min) / self.mapping.interval), 1, self.doc.frames))
        self.session.go_to(frame)
