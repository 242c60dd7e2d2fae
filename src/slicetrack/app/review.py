"""Review mode of the annotation window: detections on slices and in 3D, accept, reject, correct.

:class:`ReviewMode` turns an :class:`~slicetrack.app.window.AnnotationWindow` into the review of a
detection output folder. The window keeps doing what it does for annotation (frames, boxes, undoable
edits, LK propagation, imported proposals); review adds

- the tracker's tracks of the shown sequence as the document, coloured by MDP state
  (``results/states.csv``), cylinder status or truth, labelled ``track -> cylinder``;
- a sortable table of the cylinders and a Review menu: accept (Y), reject (N), back to pending (U),
  next/previous cylinder (] / [), recover the selected track's cylinder again (R), load a truth;
- the 3D dock: the cloud of ``labels.ply`` coloured by label, every cylinder as one mesh (one actor)
  coloured by id, score, status or truth, the selection outlined, missed truth cylinders in yellow;
- after a box of a track is corrected, its cylinder is recovered again on a worker thread;
- with a truth loaded, the evaluation's ratios in a panel, true/false/missed colours everywhere.

Selecting a cylinder anywhere (table, a box on a slice, ``P`` over it in 3D) selects it everywhere:
the slice view switches to its sequence and jumps to its first frame with its track selected.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QColor
from PySide6.QtWidgets import QCheckBox, QComboBox, QDockWidget, QFileDialog, QLabel, QTextBrowser, QToolBar

from slicetrack.annotator.interchange import load_imported
from slicetrack.annotator.review import Review
from slicetrack.app.cylinder_table import STATUS_COLOURS, TRUTH_COLOURS, QtCylinderTable
from slicetrack.app.qt_util import track_colour
from slicetrack.app.workers import Job, run_job
from slicetrack.geometry.cylinders import Cylinder

__all__ = ["ReviewMode", "STATE_COLOURS", "COLOUR_MODES", "open_review"]

#: MDP state colours (Fig. 5): Positive yellow, Online green, Offline orange, Negative red.
STATE_COLOURS = {"Positive": QColor(250, 230, 70), "Online": QColor(80, 220, 120), "Offline": QColor(255, 150, 40),
                 "Negative": QColor(235, 70, 70)}
#: what boxes and cylinders are coloured by
COLOUR_MODES = ("state", "id", "status", "score", "truth")
_NO_CYLINDER = QColor(140, 140, 150)


def _rgb(c: QColor) -> tuple[int, int, int]:
    return (c.red(), c.green(), c.blue())


def _score_colour(score: float) -> QColor:
    """Matplotlib's viridis: low scores purple, high ones yellow."""
    from matplotlib import colormaps

    r, g, b, _ = colormaps["viridis"](float(np.clip(score, 0.0, 1.0)))
    return QColor(int(round(r * 255)), int(round(g * 255)), int(round(b * 255)))


class ReviewMode:
    """The review of one detection output in a window.

    Parameters
    ----------
    window : AnnotationWindow
    out : str or Path
        ``OUT/`` of ``slicetrack detect``.
    truth : str or Path, optional
        A truth to compare against (``scene.json``, or a reviewed ``cylinders.json``/``.csv``).
    """

    RECOVER_DELAY_MS = 400

    def __init__(self, window, out: str | Path, *, truth: str | Path | None = None) -> None:
        self.window = window
        self.review = Review(out)
        self.colour_mode = "state"
        self.seq_name = next(iter(self.review.sequences))
        self.evaluation = None
        self._cloud = None                 # (xyz relative to the first mapping's origin, labels) once read
        self._cloud_job: Job | None = None
        self._after_cloud: list = []
        self._recover_jobs: list[Job] = []
        #: (sequence, track) -> Track.content_key() when its cylinder was last fitted
        self._keys: dict[tuple[str, int], int] = {}
        self._watched: set[str] = set()
        self._section_cache: dict[tuple[int, str, int], object] = {}
        self._saved_docs = {n: s.document.revision for n, s in self.review.sequences.items()}
        self._selecting = False
        self.last_select_ms = 0.0
        window.review = self
        self._build()
        self.review.subscribe(self._on_review)
        self.show_sequence(self.seq_name)
        if truth is not None:
            self.load_truth(truth)
        self._update_panel()
        if self.review.note:
            window.statusBar().showMessage(self.review.note, 20_000)

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        w = self.window
        self.table = QtCylinderTable(self.review, w)
        self.table.cylinderActivated.connect(self.select)
        dock = QDockWidget("Cylinders", w)
        dock.setObjectName("cylinders")
        dock.setWidget(self.table)
        w.addDockWidget(Qt.DockWidgetArea.LeftDockWidgetArea, dock)
        self.table_dock = dock
        self.panel = QTextBrowser(w)
        self.panel.setMinimumWidth(300)
        pdock = QDockWidget("Review", w)
        pdock.setObjectName("review panel")
        pdock.setWidget(self.panel)
        w.addDockWidget(Qt.DockWidgetArea.LeftDockWidgetArea, pdock)
        self.panel_dock = pdock

        bar = QToolBar("Review", w)
        bar.setObjectName("review")
        w.addToolBar(bar)
        bar.addWidget(QLabel(" sequence "))
        self.seq_box = QComboBox()
        self.seq_box.addItems([f"seq-{n}" for n in self.review.sequences])
        self.seq_box.currentIndexChanged.connect(lambda i: self.show_sequence(list(self.review.sequences)[i]))
        bar.addWidget(self.seq_box)
        bar.addWidget(QLabel(" colour by "))
        self.colour_box = QComboBox()
        self.colour_box.addItems(COLOUR_MODES)
        self.colour_box.currentTextChanged.connect(self.set_colour_mode)
        bar.addWidget(self.colour_box)
        self.proposals_box = QCheckBox("proposals")
        self.proposals_box.setToolTip("show det/det.txt: click one, Enter makes it a new track")
        self.proposals_box.toggled.connect(self.show_proposals)
        bar.addWidget(self.proposals_box)
        for wid in (self.seq_box, self.colour_box, self.proposals_box):
            wid.setFocusPolicy(Qt.FocusPolicy.NoFocus)

        m = w.menuBar().addMenu("&Review")
        w._action(m, "Accept cylinder", "Y", lambda: self.set_status("accepted"))
        w._action(m, "Reject cylinder", "N", lambda: self.set_status("rejected"))
        w._action(m, "Back to pending", "U", lambda: self.set_status("pending"))
        w._action(m, "Next cylinder", "]", lambda: self.step_cylinder(1))
        w._action(m, "Previous cylinder", "[", lambda: self.step_cylinder(-1))
        w._action(m, "Recover the selected track's cylinder", "R", self.recover_selected)
        m.addSeparator()
        w._action(m, "Load truth…", "Ctrl+T", self._ask_truth)
        w._action(m, "Retrain the detector on the reviewed tracks…", "Ctrl+Shift+R", self.retrain_dialog)
        self.menu = m
        self._recover_timer = QTimer(w)
        self._recover_timer.setSingleShot(True)
        self._recover_timer.setInterval(self.RECOVER_DELAY_MS)
        self._recover_timer.timeout.connect(self._recover_changed)

    # ------------------------------------------------------------------ sequences
    @property
    def sequence(self):
        return self.review.sequences[self.seq_name]

    def show_sequence(self, name: str) -> None:
        """Show one sequence of the output (its tracks become the window's document)."""
        self.seq_name = name
        s = self.review.sequences[name]
        for tid, t in s.document.tracks.items():
            self._keys.setdefault((name, tid), t.content_key())
        self.window.open_sequence(s.folder.path, document=s.document)
        if name not in self._watched:         # once per document, whatever the switching
            self._watched.add(name)
            s.document.subscribe(lambda what, detail: self._recover_timer.start())
        i = list(self.review.sequences).index(name)
        if self.seq_box.currentIndex() != i:
            self.seq_box.blockSignals(True)
            self.seq_box.setCurrentIndex(i)
            self.seq_box.blockSignals(False)
        if self.proposals_box.isChecked():
            self.show_proposals(True)
        if self.review.selected is not None:
            tracks = self.review.tracks_of(self.review.selected, name)
            self._selecting = True             # the track follows the cylinder, not the other way
            try:
                self.window.session.select(tracks[0] if tracks else None)
            finally:
                self._selecting = False
        self.window._update_title()

    def title(self) -> str:
        c = self.review.counts()
        dirty = self.dirty
        return (f"slicetrack review - {self.review.out.name} [seq-{self.seq_name}]  {c['accepted']} accepted, "
                f"{c['rejected']} rejected, {c['pending']} pending{' *' if dirty else ''}")

    @property
    def dirty(self) -> bool:
        return self.review.dirty or any(s.document.revision != self._saved_docs.get(n)
                                        for n, s in self.review.sequences.items())

    def show_proposals(self, on: bool) -> None:
        """Show the sequence's ``det/det.txt`` as proposals (click one, Enter makes it a track)."""
        det = self.sequence.folder.path / "det" / "det.txt"
        if on and det.is_file():
            self.window.session.set_imported(load_imported(det))
        else:
            self.window.session.set_imported(None)

    # ------------------------------------------------------------------ colours
    def set_colour_mode(self, mode: str) -> None:
        if mode not in COLOUR_MODES:
            raise ValueError(f"colour mode {mode!r}: expected one of {', '.join(COLOUR_MODES)}")
        self.colour_mode = mode
        if self.colour_box.currentText() != mode:
            self.colour_box.setCurrentText(mode)
        self.window._refresh_boxes()
        self.update_3d(cylinders=True)

    def cylinder_colour(self, cid: int | None) -> QColor:
        """A cylinder's colour under the current mode (``state`` colours cylinders by id)."""
        if cid is None:
            return _NO_CYLINDER
        mode = self.colour_mode
        if mode == "status":
            return STATUS_COLOURS[self.review.status(cid)]
        if mode == "score":
            return _score_colour(self.review.cylinder(cid).score)
        if mode == "truth":
            t = self.review.truth_status(cid)
            return _NO_CYLINDER if t is None else TRUTH_COLOURS[t]
        return track_colour(cid)

    def box_styles(self, frame: int) -> dict[int, tuple[QColor, str]]:
        """Colour and label of every track box in ``frame`` (the window asks before drawing)."""
        s = self.sequence
        out = {}
        for tid, _, _ in s.document.boxes_in(frame):
            cid = self.review.cylinder_of(self.seq_name, tid)
            state = s.state_at(frame, tid)
            if self.colour_mode == "state":
                colour = STATE_COLOURS.get(state, _NO_CYLINDER)
            else:
                colour = self.cylinder_colour(cid)
            label = f"{tid}" + (f" {state}" if state else "") + (f" c{cid}" if cid is not None else " no cyl")
            if cid is not None and self.review.status(cid) != "pending":
                label += {"accepted": " [ok]", "rejected": " [rej]"}[self.review.status(cid)]
            out[tid] = (colour, label)
        return out

    def extra_boxes(self, frame: int) -> list:
        """Missed truth cylinders' sections in ``frame`` as ``(box, colour, label)``."""
        out = []
        if self.review.truth:
            for t in self.review.missed():
                key = (t.id, self.seq_name, frame)
                if key not in self._section_cache:
                    self._section_cache[key] = self.sequence.section_box(t, frame)
                box = self._section_cache[key]
                if box is not None:
                    out.append((box, TRUTH_COLOURS["missed"], f"missed truth {t.id}"))
        return out

    # ------------------------------------------------------------------ selection
    def select(self, cid: int | None) -> None:
        """Select a cylinder everywhere."""
        self.review.select(cid)

    def track_selected(self, tid: int | None) -> None:
        """The window selected a track (a click on its box): select its cylinder."""
        if self._selecting or tid is None:
            return
        cid = self.review.cylinder_of(self.seq_name, tid)
        if cid is not None:
            self.review.select(cid)

    def _jump_to(self, cid: int) -> None:
        name, frame, tid = self.review.home_of(cid)
        local = self.review.home_in(cid, self.seq_name)
        self._selecting = True
        try:
            if local is not None:              # stay on this axis when the cylinder has a track here
                name, (frame, tid) = self.seq_name, local
            if name != self.seq_name:
                self.show_sequence(name)
            doc = self.sequence.document
            span = doc.tracks[tid].span() if tid in doc.tracks else None
            if span is None or not span[0] <= self.window.session.frame <= span[1]:
                self.window.session.go_to(frame)
            self.window.session.select(tid)
        finally:
            self._selecting = False

    def step_cylinder(self, delta: int) -> None:
        """Select the next (or previous) cylinder in the table's order."""
        ids = self.table.ordered_ids()
        if not ids:
            return
        cur = self.review.selected
        k = ids.index(cur) + delta if cur in ids else (0 if delta > 0 else len(ids) - 1)
        self.select(ids[k % len(ids)])

    def set_status(self, status: str) -> None:
        """Accept, reject or reset the selected cylinder (Y, N, U), then move to the next pending one
        when accepting or rejecting."""
        cid = self.review.selected
        if cid is None:
            self.window.statusBar().showMessage("select a cylinder first (table, a box, or P in 3D)", 5000)
            return
        self.review.set_status(cid, status)
        if status != "pending":
            ids = self.table.ordered_ids()
            k = ids.index(cid)
            for nxt in ids[k + 1:] + ids[:k]:
                if self.review.status(nxt) == "pending":
                    self.select(nxt)
                    break

    # ------------------------------------------------------------------ observers
    def _on_review(self, what: str, cid: int | None) -> None:
        if what == "selection":
            t0 = time.perf_counter()
            self.table.show_selected(cid)
            if cid is not None:
                self._jump_to(cid)
            self.update_3d(selection=True)
            self.last_select_ms = (time.perf_counter() - t0) * 1000
        else:
            if what == "truth" or what == "cylinders":
                self._section_cache.clear()
            if what in ("status", "cylinders") and self.review.truth:
                self._evaluate()
            self.window._refresh_boxes()
            self.update_3d(cylinders=True)
            if self.review.selected is not None:
                self.table.show_selected(self.review.selected)
        self._update_panel()
        self.window._update_title()

    # ------------------------------------------------------------------ recovery
    def changed_tracks(self) -> list[tuple[str, int]]:
        """``(sequence, track)`` of every track edited since its cylinder was last fitted (and of new
        tracks of two boxes or more)."""
        out = []
        for name, s in self.review.sequences.items():
            for tid, t in s.document.tracks.items():
                key = self._keys.get((name, tid))
                if key is None and t.count() < 2:
                    continue                   # a track just started: one box fits no cylinder
                if key != t.content_key() and t.span() is not None:
                    out.append((name, tid))
        return out

    def _recover_changed(self) -> None:
        done = set()
        for name, tid in self.changed_tracks():
            if (name, tid) not in done:
                done |= self.recover(tid, seq=name)[1]

    def recover_selected(self) -> None:
        """R: recover the selected track's cylinder again (also done by itself after an edit)."""
        tid = self.window.session.selected
        if tid is None or tid not in self.sequence.document.tracks:
            self.window.statusBar().showMessage("select a track first", 5000)
            return
        self.recover(tid)

    def track_group(self, seq: str, tid: int) -> list[tuple[str, int]]:
        """The tracks (over every sequence) behind the cylinder of track ``tid``: a cylinder fused
        from several tracks is fitted again on all of them."""
        cid = self.review.cylinder_of(seq, tid)
        if cid is None:
            return [(seq, tid)]
        group = [(n, t) for n in self.review.sequences for t in self.review.tracks_of(cid, n)
                 if self.review.cylinder_of(n, t) == cid]
        return group if (seq, tid) in group else [(seq, tid), *group]

    def with_cloud(self, then) -> None:
        """Call ``then()`` once the cloud of ``labels.ply`` is read (read on a worker thread)."""
        if self._cloud is not None:
            then()
            return
        self._after_cloud.append(then)
        if self._cloud_job is not None:
            return
        path = self.review.out / "labels.ply"
        origin = self.sequence.mapping.origin

        def work(progress, should_stop):
            from slicetrack.datasets.clouds import open_cloud

            cloud = open_cloud(path).read()
            shift = cloud.origin - origin      # float32 relative coordinates, as slicing saw them
            xyz = cloud.xyz if not shift.any() else (cloud.xyz.astype(np.float64) + shift).astype(np.float32)
            labels = cloud.fields.get("cylinder")
            return xyz, (np.zeros(len(xyz), np.int64) if labels is None else np.asarray(labels, np.int64))

        def done(result):
            self._cloud = result
            pending, self._after_cloud = self._after_cloud, []
            for f in pending:
                f()

        self._cloud_job = Job(work)
        self._cloud_job.signals.finished.connect(done)
        self._cloud_job.signals.failed.connect(lambda m: self.window.statusBar().showMessage(f"{path}: {m}", 10_000))
        run_job(self._cloud_job)

    def recover(self, tid: int, *, seq: str | None = None) -> tuple[Job | None, set[tuple[str, int]]]:
        """Fit the cylinder of track ``tid`` (of ``seq``, the shown sequence by default) again on a
        worker thread, from the boxes of every track behind that cylinder (fused when several).

        Returns
        -------
        job : Job or None
            None until the cloud is read (the fit starts then), or when the track has no box.
        group : set of (str, int)
            The tracks the fit uses.
        """
        name = seq or self.seq_name
        doc = self.review.sequences[name].document
        track = doc.tracks.get(tid)
        if track is None or track.span() is None:
            return None, set()
        group = self.track_group(name, tid)
        pieces = []
        for n, t in group:
            tr = self.review.sequences[n].document.tracks.get(t)
            if tr is None or tr.span() is None:
                continue
            key = tr.content_key()
            self._keys[(n, t)] = key
            frames = np.asarray(tr.frames(), np.int64)
            pieces.append((n, t, key, frames, np.array([tr.box_at(int(f))[0].as_tuple() for f in frames]),
                           tr.orientation or "invariant"))
        cid = self.review.cylinder_of(name, tid)
        score = self.review.cylinder(cid).score if cid is not None else 1.0
        self.window.statusBar().showMessage(f"recovering the cylinder of track {tid}"
                                            + (f" (with {len(pieces) - 1} more tracks)" if len(pieces) > 1 else "")
                                            + "…")
        job_box: list[Job] = []
        seqs = self.review.sequences

        def start():
            xyz, _ = self._cloud
            base = self.sequence.mapping.origin
            index = {n: seqs[n].folder.point_index() for n in {p[0] for p in pieces}}

            def work(progress, should_stop):
                from slicetrack.detection.recovery import fuse, recover_boxes, recovered_cylinders

                got = []
                for n, t, _, frames, boxes, orientation in pieces:
                    m = seqs[n].mapping
                    shift = m.origin - base
                    pts = xyz if not shift.any() else (xyz - shift).astype(np.float32)
                    got += recover_boxes(frames, boxes, pts, m, *index[n], orientation=orientation, track_id=t,
                                         sequence=n)
                ok = [r for r in got if r.ok]
                if len(ok) > 1:
                    ok = fuse(ok, xyz=xyz)
                reasons = [r.reason for r in got if not r.ok]
                return recovered_cylinders(ok, base), reasons

            job = Job(work)
            keys = {(n, t): key for n, t, key, *_ in pieces}
            job.signals.finished.connect(lambda res: self._recovered(name, tid, keys, score, *res))
            job.signals.failed.connect(lambda m: self.window.statusBar().showMessage(f"recovery failed: {m}", 10_000))
            self._recover_jobs.append(job)
            job_box.append(job)
            run_job(job)

        self.with_cloud(start)
        return (job_box[0] if job_box else None), {(n, t) for n, t, *_ in pieces}

    def _recovered(self, name: str, tid: int, keys: dict, score: float, cylinders: list[Cylinder],
                   reasons: list[str]) -> None:
        bar = self.window.statusBar()
        for (n, t), key in keys.items():       # edited again since: a newer fit is on its way
            tr = self.review.sequences[n].document.tracks.get(t)
            if tr is None or tr.content_key() != key:
                return
        if not cylinders:
            bar.showMessage(f"track {tid}: no cylinder ({'; '.join(reasons) or 'no fit'})", 10_000)
            return
        cylinders = [replace(c, score=score) for c in cylinders]
        cid = self.review.cylinder_of(name, tid)          # now, not when the fit started
        if cid is not None:
            ids = self.review.replace(cid, cylinders)
        else:
            ids = [self.review.add(c) for c in cylinders]
            self.review.link_track(name, tid, ids[0])
        c = self.review.cylinder(ids[0])
        bar.showMessage(f"track {tid}: cylinder {ids[0]} recovered, radius {c.radius:.3f} m, length {c.length:.2f} m"
                        + (f" (+{len(ids) - 1} pieces cut at flanges)" if len(ids) > 1 else ""), 10_000)
        self.review.select(ids[0])

    # ------------------------------------------------------------------ truth
    def _ask_truth(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self.window, "Load a truth (scene.json or cylinders.json/.csv)",
                                              str(self.review.out), "Truth (*.json *.csv)")
        if path:
            self.load_truth(path)

    def load_truth(self, path: str | Path) -> None:
        """Compare with a truth file: true/false/missed colours and the evaluation's ratios."""
        from slicetrack.datasets.cylinders_file import read_truth_cylinders

        self.truth_path = Path(path)
        self._truth = [Cylinder.from_json(r) for r in read_truth_cylinders(path)]
        self._evaluate()
        if self.colour_mode in ("state", "id"):
            self.set_colour_mode("truth")

    def _evaluate(self) -> None:
        from slicetrack.evaluation.cylinders import evaluate_cylinders

        axes = [s.mapping.axis for s in self.review.sequences.values()]
        interval = self.sequence.mapping.interval
        shown = self.review.cylinders(("pending", "accepted"))
        self.evaluation = evaluate_cylinders(shown, self._truth, slicing_axes=axes, interval=interval)
        self.review.set_truth(self._truth, self.evaluation.matches)

    def _update_panel(self) -> None:
        c = self.review.counts()
        html = [f"<b>{self.review.out}</b><br>{len(self.review.entries)} cylinders: "
                f"<span style='color:#5ad26e'>{c['accepted']} accepted</span>, "
                f"<span style='color:#e65046'>{c['rejected']} rejected</span>, {c['pending']} pending"]
        sel = self.review.selected
        if sel is not None:
            cyl = self.review.cylinder(sel)
            e = self.review.entries[sel]
            html.append(f"<h3>cylinder {sel}</h3>radius {cyl.radius:.3f} m, length {cyl.length:.2f} m, "
                        f"{cyl.orientation or 'orientation unknown'}, {cyl.n_points} points, score {cyl.score:.2f}<br>"
                        f"p0 ({', '.join(f'{v:.3f}' for v in cyl.p0)})<br>p1 ({', '.join(f'{v:.3f}' for v in cyl.p1)})"
                        f"<br>status <b>{e.status}</b>{' (corrected)' if e.corrected else ''}")
        if self.evaluation is not None:
            ev = self.evaluation
            st, al = ev.strict.total, ev.all.total

            def fmt(r):
                return (f"recall {r.recall:.3f}, precision {r.precision:.3f} "
                        f"({r.n_recognised} of {r.n_truth}, {r.n_false} false)")

            html.append(f"<h3>against {self.truth_path.name}</h3>(rejected cylinders left out)<br>"
                        f"strict (crossing >= {ev.min_frames} frames): {fmt(st)}<br>all: {fmt(al)}<br>"
                        f"<span style='color:#ffc828'>missed: {len(ev.missed)}</span>, "
                        f"<span style='color:#e65046'>false: {len(ev.false_ids)}</span>")
        html.append("<p style='color:#888'>Y accept, N reject, U pending, ] / [ next / previous, R recover, "
                    "Ctrl+S save (review/ and gt/), 3 the 3D view</p>")
        self.panel.setHtml("".join(html))

    # ------------------------------------------------------------------ 3D
    def show_3d(self) -> None:
        """Open the 3D dock: the labelled cloud (read on a worker thread) and the cylinders."""
        w = self.window
        if w.view3d is not None:
            return
        w.add_3d_dock()
        dock = w.dock3d
        tracks = w.findChild(QDockWidget, "tracks")
        if tracks is not None:                 # the 3D view gets most of the right side
            w.splitDockWidget(tracks, dock, Qt.Orientation.Vertical)
            def share():
                h = max(w.height(), 400)
                w.resizeDocks([tracks, dock], [h // 4, 3 * h // 4], Qt.Orientation.Vertical)

            share()
            QTimer.singleShot(0, share)        # again once the dock is laid out
        w.view3d.pointPicked.connect(self._picked_3d)
        self.update_3d(cylinders=True)
        self.with_cloud(self._show_cloud)

    #: a render of the cloud should take at most this (ms); a slower renderer gets fewer points
    RENDER_BUDGET_MS = 50.0
    MIN_DISPLAY_POINTS = 100_000

    def _show_cloud(self) -> None:
        """The labelled cloud, decimated to the display budget, then decimated further while one
        render takes longer than :attr:`RENDER_BUDGET_MS` (software OpenGL on two cores draws a few
        million points per second; a GPU draws the whole budget in a few ms)."""
        from slicetrack.app.view3d import MAX_DISPLAY_POINTS

        w = self.window
        if w.view3d is None:
            return
        budget = MAX_DISPLAY_POINTS
        while True:
            shown = self._cloud_actor(budget)
            w.view3d.render()                  # the first render uploads the points
            t = time.perf_counter()
            w.view3d.render()
            ms = (time.perf_counter() - t) * 1000
            if ms <= self.RENDER_BUDGET_MS or shown <= self.MIN_DISPLAY_POINTS:
                break
            budget = max(self.MIN_DISPLAY_POINTS, int(shown * 0.8 * self.RENDER_BUDGET_MS / ms))
        self.display_points, self.display_render_ms = shown, ms
        self.update_3d(cylinders=True)

    def _cloud_actor(self, budget: int) -> int:
        from slicetrack.app.view3d import decimated

        xyz, labels = decimated(*self._cloud, budget=budget)     # before any copy
        rgb = np.full((len(xyz), 3), 120, np.uint8)
        lab = labels > 0
        if lab.any():
            ids = np.unique(labels[lab])
            table = np.zeros((int(ids.max()) + 1, 3), np.uint8)
            for i in ids.tolist():
                table[i] = _rgb(track_colour(int(i)))
            rgb[lab] = (0.6 * table[labels[lab]] + 0.4 * 120).astype(np.uint8)
        return self.window.view3d.set_cloud_colours(xyz + self.sequence.mapping.origin, rgb)

    def update_3d(self, *, cylinders: bool = False, selection: bool = False) -> None:
        """Redraw the slice plane (always), the cylinders and the selection outline when asked."""
        v = self.window.view3d
        if v is None:
            return
        plane = (self.seq_name, self.window.session.frame)
        if plane == getattr(self, "_plane", None) and not (cylinders or selection):
            return
        self._plane = plane
        v.set_plane(self.sequence.mapping, self.window.session.frame)
        if cylinders or not getattr(self, "_drawn_once", False):
            self._drawn_once = True
            shown = self._drawn()
            p0, p1, r = _arrays(shown)
            rgb = np.array([_rgb(self.cylinder_colour(c.id)) for c in shown], np.uint8).reshape(-1, 3)
            v.set_cylinders(p0, p1, r, rgb)
            missed = self.review.missed() if self.review.truth else []
            if missed:
                mp0, mp1, mr = _arrays(missed)
                v.set_cylinders(mp0, mp1, mr, np.tile(_rgb(TRUTH_COLOURS["missed"]), (len(missed), 1)),
                                name="missed", opacity=0.35)
            else:
                v.clear("missed")
            selection = True
        if selection:
            sel = self.review.selected
            if sel is None:
                v.clear("selected")
            else:
                c = self.review.cylinder(sel)
                p0, p1, r = _arrays([c])
                v.set_cylinders(p0, p1, r * 1.15 + 0.01, np.array([[255, 255, 255]], np.uint8), name="selected",
                                opacity=1.0, style="wireframe")
                v.look_at(c.midpoint)
        v.schedule_render()

    def _drawn(self) -> list[Cylinder]:
        """The cylinders the 3D view draws (and picks): rejected ones only when coloured by status."""
        return self.review.cylinders() if self.colour_mode == "status" else self.review.cylinders(("pending", "accepted"))

    def _picked_3d(self, x: float, y: float, z: float) -> None:
        """P in 3D: the cylinder whose surface is nearest the point (within its radius), else the
        slice of the point."""
        p = np.array([x, y, z])
        best, dist = None, np.inf
        for c in self._drawn():
            d = c.axis
            t = float(np.clip((p - c.p0) @ d, 0.0, c.length))
            off = float(np.linalg.norm(p - c.p0 - t * d))
            gap = abs(off - c.radius)
            if gap < max(c.radius, 0.05) and gap < dist:
                best, dist = c.id, gap
        if best is not None:
            self.select(best)
            return
        m = self.sequence.mapping
        frame = int(np.clip(np.rint(m.world_to_pixel(p[None])[0, 2]), 1, self.sequence.document.frames))
        self.window.session.go_to(frame)

    # ------------------------------------------------------------------ retraining
    def retrain_dialog(self):
        """The train dialog, its detector tab filled with this output's sequences (their ``gt/`` is
        what saving the review wrote) and a model folder beside them; the review is saved first so
        the training data are the reviewed tracks. Returns the dialog."""
        from slicetrack.app.run_dialogs import TrainDialog

        self.save()
        dlg = TrainDialog(self.window, base_dir=self.review.out)
        dlg.set_mode("detector")
        dlg.det_sequences.set_paths([str(s.folder.path) for s in self.review.sequences.values()])
        dlg.det_out.setText(str(self.review.out / "model-reviewed"))
        self.window._run_dialogs = [*getattr(self.window, "_run_dialogs", []), dlg]
        dlg.show()
        return dlg

    # ------------------------------------------------------------------ saving
    def save(self) -> dict:
        """Ctrl+S: ``OUT/review/`` (accepted cylinders, state) and every sequence's ``gt/``."""
        paths = self.review.save()
        self._saved_docs = {n: s.document.revision for n, s in self.review.sequences.items()}
        c = self.review.counts()
        msg = (f"saved {c['accepted']} accepted cylinders to {paths['cylinders']} and their tracks to "
               + ", ".join(str(p) for k, p in paths.items() if k.startswith("gt ")))
        if c["pending"]:
            msg += f"; {c['pending']} still pending (left out of gt/)"
        self.window.statusBar().showMessage(msg, 10_000)
        self.window._update_title()
        return paths

    def autosave(self) -> None:
        """The window's autosave timer: the review state only (never gt/)."""
        if self.dirty:
            self.review.save_state()


def _arrays(cylinders: list[Cylinder]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not cylinders:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    return (np.array([c.p0 for c in cylinders]), np.array([c.p1 for c in cylinders]),
            np.array([c.radius for c in cylinders]))


def open_review(window, out: str | Path, *, truth: str | Path | None = None) -> ReviewMode:
    """Put ``window`` in review mode on a detection output folder."""
    return ReviewMode(window, out, truth=truth)
