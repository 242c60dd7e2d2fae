"""Every step from the GUI: dialogs that synthesise data, train the models and detect cylinders.

Each dialog is a form of the command line's options (with its defaults), output path choosers, a Run
button that starts the work in a :class:`~slicetrack.app.job_panel.JobPanel` on a worker thread
(cancellable), and an ``outputReady(path)`` signal carrying the output path after a successful run:

- :class:`SynthDialog`: ``slicetrack synth patches | scene | sequence``, with a preview of what it made;
- :class:`TrainDialog`: ``slicetrack train detector | tracker``, with progress per stage and the
  training figures the trainers record;
- :class:`DetectDialog`: ``slicetrack detect``.

They call the library functions behind those commands, never a subprocess.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QColor, QFont, QImage, QPainter, QPen, QPixmap
from PySide6.QtWidgets import (QAbstractItemView, QCheckBox, QComboBox, QDialog, QDoubleSpinBox, QFileDialog,
                               QFormLayout, QHBoxLayout, QLabel, QLineEdit, QListWidget, QListWidgetItem,
                               QPushButton, QSizePolicy, QSpinBox, QTabWidget, QVBoxLayout, QWidget)

from slicetrack.app.job_panel import JobPanel, PlotFeed
from slicetrack.app.qt_util import to_qimage
from slicetrack.errors import ParameterError, SlicetrackError

__all__ = ["PathField", "PathList", "SynthDialog", "TrainDialog", "DetectDialog", "plot_detector_figures",
           "plot_tracker_figures", "axis_stages"]


# ---------------------------------------------------------------------- small widgets
class PathField(QWidget):
    """A path in a line edit with a "…" button opening a file dialog.

    Parameters
    ----------
    mode : {"dir", "file"}
        Choose a folder (to read or to create) or an existing file.
    text : str
        Initial path.
    placeholder : str
        Shown while empty.
    caption, filter : str
        Of the file dialog.
    """

    def __init__(self, text: str = "", *, mode: str = "dir", placeholder: str = "", caption: str = "",
                 filter: str = "", parent: QWidget | None = None) -> None:
        super().__init__(parent)
        if mode not in ("dir", "file"):
            raise ValueError(f"mode {mode!r}: must be 'dir' or 'file'")
        self.mode, self.caption, self.filter = mode, caption, filter
        self.edit = QLineEdit(text)
        self.edit.setPlaceholderText(placeholder)
        self.edit.setMinimumWidth(260)
        self.button = QPushButton("…")
        self.button.setFixedWidth(32)
        self.button.clicked.connect(self.browse)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.edit, 1)
        lay.addWidget(self.button)

    def text(self) -> str:
        return self.edit.text().strip()

    def setText(self, text: str) -> None:  # noqa: N802 (Qt naming)
        self.edit.setText(str(text))

    def path(self) -> Path | None:
        """The path entered, or None when the field is empty."""
        t = self.text()
        return Path(t).expanduser() if t else None

    def browse(self) -> None:
        start = self.text() or str(Path.cwd())
        if self.mode == "dir":
            got = QFileDialog.getExistingDirectory(self, self.caption or "Folder", start)
        else:
            got, _ = QFileDialog.getOpenFileName(self, self.caption or "File", start, self.filter)
        if got:
            self.setText(got)


class PathList(QWidget):
    """Several folders (editable items: a training sequence may be written ``PATH:N``), Add… and Remove."""

    def __init__(self, paths: list[str] | None = None, *, caption: str = "Folder",
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.caption = caption
        self.list = QListWidget()
        self.list.setSelectionMode(QAbstractItemView.SelectionMode.ExtendedSelection)
        self.list.setMaximumHeight(78)
        self.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Maximum)
        add, remove = QPushButton("Add…"), QPushButton("Remove")
        add.clicked.connect(self._add)
        remove.clicked.connect(self._remove)
        buttons = QVBoxLayout()
        buttons.addWidget(add)
        buttons.addWidget(remove)
        buttons.addStretch(1)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.list, 1)
        lay.addLayout(buttons)
        self.set_paths(paths or [])

    def paths(self) -> list[str]:
        return [t for t in (self.list.item(i).text().strip() for i in range(self.list.count())) if t]

    def set_paths(self, paths: list) -> None:
        self.list.clear()
        for p in paths:
            self.add_path(str(p))

    def add_path(self, path: str) -> None:
        item = QListWidgetItem(str(path))
        item.setFlags(item.flags() | Qt.ItemFlag.ItemIsEditable)
        self.list.addItem(item)

    def _add(self) -> None:
        got = QFileDialog.getExistingDirectory(self, self.caption, str(Path.cwd()))
        if got:
            self.add_path(got)

    def _remove(self) -> None:
        for item in self.list.selectedItems():
            self.list.takeItem(self.list.row(item))


def _dspin(value: float, lo: float, hi: float, *, decimals: int = 4, step: float | None = None,
           tip: str = "") -> QDoubleSpinBox:
    s = QDoubleSpinBox()
    s.setDecimals(decimals)
    s.setRange(lo, hi)
    s.setSingleStep(step if step is not None else max(10 ** -decimals, abs(value) / 10 or 0.1))
    s.setValue(value)
    s.setToolTip(tip)
    return s


def _ispin(value: int, lo: int, hi: int, *, tip: str = "") -> QSpinBox:
    s = QSpinBox()
    s.setRange(lo, hi)
    s.setValue(value)
    s.setToolTip(tip)
    return s


def _render_combo() -> QComboBox:
    c = QComboBox()
    c.addItems(["log", "binary"])
    c.setToolTip("point count to grey level")
    return c


def _form_tab(tabs: QTabWidget, title: str, rows) -> None:
    """Add a tab page with a form of ``(label, widget)`` rows at its top."""
    page = QWidget()
    lay = QVBoxLayout(page)
    form = QFormLayout()
    lay.addLayout(form)
    lay.addStretch(1)
    for label, widget in rows:
        form.addRow(label, widget)
    tabs.addTab(page, title)


def _required(field: PathField, what: str) -> Path:
    p = field.path()
    if p is None:
        raise ParameterError(f"choose the {what}")
    return p


# ---------------------------------------------------------------------- the common dialog
class _RunDialog(QDialog):
    """Options on the left, a preview or plots on the right, the job panel and Run / Close below.

    Subclasses give :meth:`_prepare` (the job and its output path, raising SlicetrackError on bad
    options) and :meth:`_show_result`.
    """

    outputReady = Signal(str)   # the output path, after a successful run

    def __init__(self, title: str, parent: QWidget | None, *, what: str, plots: bool = False,
                 preview: bool = False) -> None:
        super().__init__(parent)
        self.setWindowTitle(title)
        self.output_path: Path | None = None
        self.panel = JobPanel(self, plots=plots, what=what)
        self.options = QWidget()
        self.options.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Maximum)
        top = QHBoxLayout()
        top.addWidget(self.options, 0, Qt.AlignmentFlag.AlignTop)
        self.preview: QLabel | None = None
        if preview:
            self.preview = QLabel("the preview appears here after a run")
            self.preview.setAlignment(Qt.AlignmentFlag.AlignCenter)
            self.preview.setMinimumSize(360, 280)
            self.preview.setFrameShape(QLabel.Shape.StyledPanel)
            self.preview.setStyleSheet("color: gray;")
            top.addWidget(self.preview, 1)
        if plots and self.panel.plot_area is not None:
            top.addWidget(self.panel.plot_area, 1)   # the panel's plots beside the options
        lay = QVBoxLayout(self)
        lay.addLayout(top, 1)
        lay.addWidget(self.panel)
        row = QHBoxLayout()
        row.addStretch(1)
        self.run_button = QPushButton("Run")
        self.run_button.setDefault(True)
        self.run_button.clicked.connect(self.run)
        self.close_button = QPushButton("Close")
        self.close_button.clicked.connect(self.reject)
        row.addWidget(self.run_button)
        row.addWidget(self.close_button)
        lay.addLayout(row)
        self.panel.succeeded.connect(self._succeeded)
        self.panel.ended.connect(lambda _state: self.run_button.setEnabled(True))

    # subclass hooks -------------------------------------------------------
    def _prepare(self) -> tuple[Callable[..., Any], Path]:
        raise NotImplementedError

    def _show_result(self, result: Any) -> None:
        raise NotImplementedError

    # running ---------------------------------------------------------------
    def run(self):
        """Start the job with the options entered (what the Run button does).

        Returns
        -------
        Job or None
            None when the options are refused (the reason is in the panel's status line).
        """
        if self.panel.running:
            return None
        try:
            fn, out = self._prepare()
        except SlicetrackError as exc:
            self.panel.show_error(str(exc))
            return None
        self.output_path = out
        self.run_button.setEnabled(False)
        if self.preview is not None:
            self.preview.clear()
            self.preview.setText("running…")
        return self.panel.start(fn)

    def cancel(self) -> None:
        """Cancel the running job (the panel's Cancel button)."""
        self.panel.cancel()

    def _succeeded(self, result: Any) -> None:
        try:
            self._show_result(result)
        except Exception as exc:  # a preview that cannot be drawn must not hide the result
            self.panel.set_result_text(f"{self.panel.message}  (preview failed: {exc})")
        self.outputReady.emit(str(self.output_path))

    def reject(self) -> None:
        if self.panel.running:
            self.panel.cancel()      # the work stops at its next progress report
        super().reject()

    def show_image(self, img: QImage | QPixmap | str | Path, caption: str = "") -> None:
        """Put an image (scaled to fit) in the preview."""
        if self.preview is None:
            return
        pm = img if isinstance(img, QPixmap) else QPixmap.fromImage(img) if isinstance(img, QImage) \
            else QPixmap(str(img))
        if pm.isNull():
            self.preview.setText(f"no preview ({img})")
            return
        self.preview.setStyleSheet("")
        self.preview.setPixmap(pm.scaled(480, 380, Qt.AspectRatioMode.KeepAspectRatio,
                                         Qt.TransformationMode.SmoothTransformation))
        self.preview.setToolTip(caption)


# ---------------------------------------------------------------------- synth
def _patch_grid(folder: Path, *, per_label: int = 4, tile: int = 96) -> QImage:
    """A few patches of each label of a patch folder, in a grid with their labels."""
    rows: dict[str, list[str]] = {"invariant": [], "variant": [], "negative": []}
    with open(folder / "index.csv", newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            if len(rows.setdefault(r["label"], [])) < per_label:
                rows[r["label"]].append(r["file"])
    labels = [k for k, v in rows.items() if v]
    cap = 16
    img = QImage(per_label * (tile + 6) + 90, max(len(labels), 1) * (tile + cap + 6), QImage.Format.Format_RGB888)
    img.fill(QColor(40, 40, 40))
    p = QPainter(img)
    p.setPen(QColor(230, 230, 230))
    p.setFont(QFont("Sans", 8))
    for i, label in enumerate(labels):
        y = i * (tile + cap + 6) + 3
        p.drawText(4, y + tile // 2, label)
        for j, name in enumerate(rows[label]):
            patch = QImage(str(folder / "img" / name))
            if patch.isNull():
                continue
            scaled = patch.scaled(tile, tile, Qt.AspectRatioMode.KeepAspectRatio,
                                  Qt.TransformationMode.FastTransformation)
            x = 90 + j * (tile + 6)
            p.drawImage(x + (tile - scaled.width()) // 2, y + (tile - scaled.height()) // 2, scaled)
            p.drawText(x, y + tile + cap - 3, f"{patch.width()}×{patch.height()} px")
    p.end()
    return img


def _first_slice(folder: Path) -> tuple[QImage, int]:
    """The first frame of a sequence holding a gt box (else the first holding points), in colour,
    with its gt boxes drawn; and that frame's number."""
    from slicetrack.datasets.sequence import SequenceFolder

    seq = SequenceFolder(folder)
    counts = seq.slices_json().get("counts") or []
    frame = next((i + 1 for i, c in enumerate(counts) if c > 0), 1)
    gt = seq.read_gt() if seq.has_gt() else None
    if gt is not None and len(gt):
        frame = int(np.min(gt.frame))
    img = seq.read_image(frame)
    rgb = to_qimage(np.repeat(img[:, :, None], 3, axis=2))
    if gt is not None:
        rows = gt.select(gt.frame == frame)
        p = QPainter(rgb)
        p.setPen(QPen(QColor(0, 220, 90), max(2, img.shape[1] // 250)))
        for left, top, w, h in rows.boxes:
            p.drawRect(int(left) - 1, int(top) - 1, int(w), int(h))
        p.end()
    return rgb, frame


class SynthDialog(_RunDialog):
    """Synthesise training patches, a scene or a scene's sequence (``slicetrack synth ...``).

    Three tabs, one per command, with the command's options and defaults; Run runs the visible tab.
    After a run the preview shows a few patches of each label (patches), the scene's ``preview.png``
    (scene), or the first slice holding a gt box, with its gt boxes drawn (sequence).

    Parameters
    ----------
    parent : QWidget, optional
    base_dir : Path, optional
        Folder the default output paths are in (the working directory by default).
    scene : Path, optional
        Scene folder pre-filled in the sequence tab.

    Signals
    -------
    outputReady(str)
        The folder written, after a successful run.
    """

    def __init__(self, parent: QWidget | None = None, *, base_dir: str | Path | None = None,
                 scene: str | Path | None = None) -> None:
        super().__init__("Synthesise data", parent, what="synthesising", preview=True)
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        self.tabs = QTabWidget()
        QVBoxLayout(self.options).addWidget(self.tabs)

        # patches
        self.patches_out = PathField(str(base / "patches"), caption="Patch folder")
        self.patches_cylinders = _ispin(60, 1, 100_000, tip="synthetic cylinders")
        self.patches_per_cylinder = _ispin(20, 1, 10_000, tip="patches cut from each")
        self.patches_negatives = _dspin(1.0, 0.0, 100.0, decimals=2, step=0.5, tip="negatives per positive")
        self.patches_seed = _ispin(0, 0, 2**31 - 1)
        self.patches_angle_step = _dspin(5.0, 0.1, 90.0, decimals=2, step=1.0, tip="plane rotation step, degrees")
        self.patches_plane_step = _dspin(0.01, 0.0005, 1.0, step=0.005, tip="plane position step, m")
        self.patches_axis_step = _dspin(0.01, 0.0005, 1.0, step=0.005, tip="rotation-axis step, m")
        self.patches_pixel = _dspin(0.01, 0.0005, 1.0, step=0.005)
        self.patches_half_width = _dspin(0.035, 0.0005, 5.0, step=0.005)
        self.patches_render = _render_combo()
        _form_tab(self.tabs, "Patches", (
            ("patch folder", self.patches_out), ("cylinders", self.patches_cylinders),
            ("per cylinder", self.patches_per_cylinder), ("negatives", self.patches_negatives),
            ("seed", self.patches_seed), ("angle step (°)", self.patches_angle_step),
            ("plane step (m)", self.patches_plane_step), ("axis step (m)", self.patches_axis_step),
            ("pixel (m)", self.patches_pixel), ("half-width (m)", self.patches_half_width),
            ("render", self.patches_render)))

        # scene
        self.scene_out = PathField(str(base / "scene"), caption="Scene folder")
        self.scene_preset = QComboBox()
        self.scene_preset.addItems(["small", "medium", "large"])
        self.scene_preset.setToolTip("small (< 1 M points), medium (~10 M) or large (> 100 M)")
        self.scene_seed = _ispin(0, 0, 2**31 - 1)
        self.scene_noise = _dspin(1.0, 0.0, 10.0, decimals=2, step=0.5, tip="noise, % of the radius")
        self.scene_density = _dspin(1.0, 0.01, 100.0, decimals=2, step=0.1, tip="point-count multiplier")
        self.scene_outliers = _dspin(0.002, 0.0, 0.5, step=0.001, tip="fraction of outlier points")
        _form_tab(self.tabs, "Scene", (("scene folder", self.scene_out), ("preset", self.scene_preset),
                                       ("seed", self.scene_seed), ("noise (%)", self.scene_noise),
                                       ("density", self.scene_density), ("outliers", self.scene_outliers)))

        # sequence
        self.seq_scene = PathField(str(scene) if scene else str(base / "scene"),
                                   caption="Scene folder (cloud.ply, scene.json)", placeholder="a scene folder")
        self.seq_out = PathField("", caption="Sequence folder", placeholder="(scene folder)-seq-(axis)")
        self.seq_axis = QLineEdit("z")
        self.seq_axis.setToolTip("x, y, z or nx,ny,nz")
        self.seq_interval = _dspin(0.1, 0.001, 10.0, step=0.01)
        self.seq_half_width = _dspin(0.035, 0.0005, 5.0, step=0.005)
        self.seq_pixel = _dspin(0.01, 0.0005, 1.0, step=0.005)
        self.seq_render = _render_combo()
        _form_tab(self.tabs, "Sequence", (("scene folder", self.seq_scene), ("sequence folder", self.seq_out),
                                          ("axis", self.seq_axis), ("interval (m)", self.seq_interval),
                                          ("half-width (m)", self.seq_half_width), ("pixel (m)", self.seq_pixel),
                                          ("render", self.seq_render)))

    def set_mode(self, mode: str) -> None:
        """Show the ``"patches"``, ``"scene"`` or ``"sequence"`` tab."""
        modes = ["patches", "scene", "sequence"]
        if mode not in modes:
            raise ValueError(f"mode {mode!r}: choose one of {modes}")
        self.tabs.setCurrentIndex(modes.index(mode))

    @property
    def mode(self) -> str:
        return ["patches", "scene", "sequence"][self.tabs.currentIndex()]

    def _prepare(self):
        from slicetrack.slicing.params import RenderSpec

        if self.mode == "patches":
            from slicetrack.synth.patches import PatchParams, generate_patches

            out = _required(self.patches_out, "patch folder")
            params = PatchParams(angle_step=self.patches_angle_step.value(), plane_step=self.patches_plane_step.value(),
                                 axis_step=self.patches_axis_step.value(), pixel=self.patches_pixel.value(),
                                 half_width=self.patches_half_width.value(),
                                 render=RenderSpec(mode=self.patches_render.currentText()))
            kw = dict(cylinders=self.patches_cylinders.value(), per_cylinder=self.patches_per_cylinder.value(),
                      negatives=self.patches_negatives.value(), params=params, seed=self.patches_seed.value())

            def work(progress, should_stop):
                meta = generate_patches(out, progress=progress, **kw)
                return {"mode": "patches", "out": out, "meta": meta}
            return work, out

        if self.mode == "scene":
            from slicetrack.synth.scene import generate_scene

            out = _required(self.scene_out, "scene folder")
            kw = dict(preset=self.scene_preset.currentText(), seed=self.scene_seed.value(),
                      noise_percent=self.scene_noise.value(), density=self.scene_density.value(),
                      outliers=self.scene_outliers.value())

            def work(progress, should_stop):
                doc = generate_scene(out, progress=progress, **kw)
                return {"mode": "scene", "out": out, "doc": doc}
            return work, out

        from slicetrack.slicing.params import SliceParams
        from slicetrack.synth.sequence_gt import write_sequence_gt

        scene = _required(self.seq_scene, "scene folder")
        axis = self.seq_axis.text().strip() or "z"
        out = self.seq_out.path() or scene.with_name(f"{scene.name}-seq-{axis if axis in 'xyz' else 'axis'}")
        params = SliceParams(axis=axis, interval=self.seq_interval.value(), half_width=self.seq_half_width.value(),
                             pixel=self.seq_pixel.value(), render=RenderSpec(mode=self.seq_render.currentText()))

        def work(progress, should_stop):
            path, gt, tracks = write_sequence_gt(scene, out, params=params, progress=progress)
            inv = sum(t.orientation == "invariant" for t in tracks)
            return {"mode": "sequence", "out": Path(path), "tracks": len(tracks), "invariant": inv,
                    "boxes": len(gt), "counting": int((gt.column("flag") == 1).sum())}
        return work, out

    def _show_result(self, r: dict) -> None:
        out = Path(r["out"])
        self.output_path = out
        if r["mode"] == "patches":
            meta = r["meta"]
            by_label: dict[str, int] = {}
            for key, n in meta["counts"].items():
                by_label[key.split("/")[0]] = by_label.get(key.split("/")[0], 0) + n
            self.panel.set_result_text(f"{out}: {meta['patches']:,} patches ("
                                       + ", ".join(f"{k} {v:,}" for k, v in sorted(by_label.items())) + ")")
            self.show_image(_patch_grid(out), "a few patches of each label")
        elif r["mode"] == "scene":
            doc = r["doc"]
            self.panel.set_result_text(f"{out}: {doc['scan']['points']:,} points, {len(doc['cylinders'])} truth "
                                       f"cylinders, {len(doc['distractors'])} distractors, {doc['seconds']:.1f} s")
            self.show_image(out / "preview.png", "preview.png")
        else:
            self.panel.set_result_text(f"{out}: {r['tracks']} tracks ({r['invariant']} invariant, "
                                       f"{r['tracks'] - r['invariant']} variant), {r['boxes']:,} boxes of which "
                                       f"{r['counting']:,} count")
            img, frame = _first_slice(out)
            self.show_image(img, f"frame {frame}, the first with a gt box, and its gt boxes")


# ---------------------------------------------------------------------- train
def plot_detector_figures(feed: PlotFeed, provenance: dict) -> None:
    """Plot the validation figures a detector's training recorded (``detector/model.json``'s
    provenance): recall against false proposals per held-back frame, precision against recall, each
    with the chosen operating point (and the one before hard-negative mining), and the windows that
    entered each cascade stage on the held-back slices. Nothing is plotted for a model trained without
    held-back frames (no validation figures exist then)."""
    v = provenance.get("validation") or {}
    curve = v.get("curve") or {}
    if not v:
        return
    feed.axes("validation", title="held-back frames: recall", xlabel="false proposals per frame",
              ylabel="recall")
    if curve.get("recall"):
        feed.curve("validation", "curve", curve["false_per_frame"], curve["recall"])
    if v.get("recall") is not None:
        feed.curve("validation", "chosen threshold", [v["false_per_frame"]], [v["recall"]], kind="marker")
    b = provenance.get("validation_before_mining") or {}
    if b.get("recall") is not None and b.get("false_per_frame") is not None:
        feed.curve("validation", "before mining", [b["false_per_frame"]], [b["recall"]], kind="marker")
    if curve.get("precision"):
        feed.axes("pr", title="precision-recall", xlabel="recall", ylabel="precision")
        feed.curve("pr", "curve", curve["recall"], curve["precision"])
        if v.get("precision") is not None and v.get("recall") is not None:
            feed.curve("pr", "chosen threshold", [v["recall"]], [v["precision"]], kind="marker")
    stages = v.get("stages") or {}
    if stages:
        feed.axes("stages", title="windows entering each stage", xlabel="", ylabel="windows (held-back frames)",
                  logy=True)
        feed.curve("stages", "windows", list(stages), list(stages.values()), kind="bar")


def live_detector_figures(feed: PlotFeed, name: str, figures: dict) -> None:
    """Plot what the detector's trainer reports while it runs: the hard negatives each mining round
    still finds per training frame (falling as the cascade learns them) and, beside the validation
    curve drawn at the end, the held-back point before mining."""
    if name == "mining":
        feed.axes("mining", title="hard-negative mining (live)", xlabel="round",
                  ylabel="false windows passed per training frame")
        feed.point("mining", "mined per frame", figures["round"], figures["mined_per_frame"])
    elif name == "validation before mining" and figures.get("recall") is not None:
        feed.axes("validation", title="held-back frames: recall", xlabel="false proposals per frame",
                  ylabel="recall")
        feed.curve("validation", "before mining", [figures["false_per_frame"]], [figures["recall"]], kind="marker")


def live_tracker_figures(feed: PlotFeed, name: str, figures: dict) -> None:
    """Plot the tracker trainer's mistakes after each pass of the mistake-driven loop, live."""
    if name == "pass":
        feed.axes("live", title="mistake-driven loop (live)", xlabel="pass", ylabel="associations")
        for key in ("wrong", "missed", "right"):
            feed.point("live", key, figures["pass"], figures[key], kind="marker")


def plot_tracker_figures(feed: PlotFeed, provenance: dict) -> None:
    """Plot what a tracker's training recorded (``tracker/model.json``'s provenance): the wrong and
    the missed associations of each pass of the mistake-driven loop, and the associations decided."""
    passes = provenance.get("passes") or []
    if not passes:
        return
    names = [f"pass {k}" for k in range(1, len(passes) + 1)]
    feed.axes("mistakes", title="mistakes per pass", xlabel="", ylabel="associations")
    feed.curve("mistakes", "wrong", names, [p["wrong"] for p in passes], kind="bar")
    feed.curve("mistakes", "missed", names, [p["missed"] for p in passes], kind="bar")
    feed.axes("decided", title="associations decided per pass", xlabel="", ylabel="associations")
    feed.curve("decided", "decided", names, [p["events"] for p in passes], kind="bar")
    feed.curve("decided", "right", names, [p["right"] for p in passes], kind="bar")


def _trained(out: Path, part: str, plot: PlotFeed, figures: Callable[[PlotFeed, dict], None]) -> dict:
    """The end of a training job: plot the figures the saved ``out/part/model.json`` records (what
    was stored, not what was meant to be) and the job's result."""
    doc = json.loads((out / part / "model.json").read_text(encoding="utf-8"))
    prov = doc.get("provenance", {})
    figures(plot, prov)
    return {"mode": part, "out": out, "provenance": prov}


class TrainDialog(_RunDialog):
    """Train the detector or the tracker (``slicetrack train detector | tracker``).

    Progress is shown per stage as the trainers report it (detector: patches, examples, mining N,
    calibrating, verifier; tracker: proposals, thresholds, bootstrap, pass K seq I/N). The plots are
    drawn **at the end** of a run, from the provenance the trainer wrote into ``model.json``: the
    trainers report counts only while they run (no false-proposal rate per mining round, no mistakes
    per pass until the pass is over), so there is nothing true to plot live. Detector: the held-back
    validation curve (recall against false proposals per frame, precision against recall) with the
    operating point and the point before mining, and the windows entering each stage
    (:func:`plot_detector_figures`). Tracker: wrong, missed and decided associations per pass
    (:func:`plot_tracker_figures`).

    Parameters
    ----------
    parent : QWidget, optional
    base_dir : Path, optional
        Folder of the default output model (the working directory by default).

    Signals
    -------
    outputReady(str)
        The model folder, after a successful run.
    """

    def __init__(self, parent: QWidget | None = None, *, base_dir: str | Path | None = None) -> None:
        super().__init__("Train", parent, what="training", plots=True)
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        self.tabs = QTabWidget()
        QVBoxLayout(self.options).addWidget(self.tabs)

        self.det_patches = PathList(caption="Patch folder")
        self.det_patches.setToolTip("patch folders (Synthesise data → Patches)")
        self.det_sequences = PathList(caption="Sequence folder with gt/")
        self.det_sequences.setToolTip("sequence folders with gt/ (edit an item to PATH:N for every N-th frame)")
        self.det_verifier_sequences = PathList(caption="Sequence folder with gt/")
        self.det_verifier_sequences.setToolTip("more sequences for the verifier stage only (PATH:N as above): it "
                                               "generalises to unseen plants only when it has seen many")
        self.det_out = PathField(str(base / "model"), caption="Model folder (MODEL/detector/)")
        self.det_seed = _ispin(0, 0, 2**31 - 1)
        self.det_mining_rounds = _ispin(1, 0, 20, tip="rounds of hard-negative mining")
        self.det_negatives_per_frame = _ispin(40, 1, 10_000, tip="random negatives per slice")
        self.det_max_false = _dspin(1.6, 0.01, 100.0, decimals=2, step=0.1,
                                    tip="the last stage's threshold leaves at most this many false proposals "
                                        "per held-back frame")
        self.det_verifier = QCheckBox("verifier stage after the ferns")
        self.det_verifier.setChecked(True)
        self.det_faithful = QCheckBox("faithful: the paper's cascade (7.1 windows, no verifier, no arcs grown)")
        self.det_profiles = QCheckBox("verifier sees occupancy profiles too")
        self.det_faithful.toggled.connect(lambda on: self.det_verifier.setEnabled(not on))
        _form_tab(self.tabs, "Detector", (("patches", self.det_patches), ("sequences", self.det_sequences),
                                          ("model folder", self.det_out), ("seed", self.det_seed),
                                          ("mining rounds", self.det_mining_rounds),
                                          ("negatives / frame", self.det_negatives_per_frame),
                                          ("max false / frame", self.det_max_false), ("", self.det_verifier),
                                          ("", self.det_faithful), ("", self.det_profiles),
                                          ("verifier sequences", self.det_verifier_sequences)))

        self.trk_detector = PathField("", caption="Model whose detector makes the proposals",
                                      placeholder="the shipped model")
        self.trk_sequences = PathList(caption="Sequence folder with gt/")
        self.trk_out = PathField(str(base / "model"), caption="Model folder (MODEL/tracker/)")
        self.trk_reuse = QCheckBox("reuse each sequence's det/ when present")
        self.trk_max_pass = _ispin(2, 1, 50, tip="passes of the mistake-driven loop")
        self.trk_seed = _ispin(0, 0, 2**31 - 1)
        _form_tab(self.tabs, "Tracker", (("detector model", self.trk_detector), ("sequences", self.trk_sequences),
                                         ("model folder", self.trk_out), ("", self.trk_reuse),
                                         ("max passes", self.trk_max_pass), ("seed", self.trk_seed)))

    def set_mode(self, mode: str) -> None:
        """Show the ``"detector"`` or ``"tracker"`` tab."""
        if mode not in ("detector", "tracker"):
            raise ValueError(f"mode {mode!r}: choose 'detector' or 'tracker'")
        self.tabs.setCurrentIndex(0 if mode == "detector" else 1)

    @property
    def mode(self) -> str:
        return "detector" if self.tabs.currentIndex() == 0 else "tracker"

    def _prepare(self):
        if self.mode == "detector":
            from slicetrack.trainer.detector import DetectorTrainingParams, faithful, train_detector

            out = _required(self.det_out, "model folder")
            patches, sequences = self.det_patches.paths(), self.det_sequences.paths()
            verifier_sequences = self.det_verifier_sequences.paths()
            if not patches and not sequences:
                raise ParameterError("train detector: give patch folders, sequences or both")
            params = DetectorTrainingParams(seed=self.det_seed.value(), mining_rounds=self.det_mining_rounds.value(),
                                            negatives_per_frame=self.det_negatives_per_frame.value(),
                                            max_false_per_frame=self.det_max_false.value(),
                                            verifier=self.det_verifier.isChecked(),
                                            profiles=self.det_profiles.isChecked())
            windows = None
            if self.det_faithful.isChecked():
                params, windows = faithful(params)

            def work(progress, should_stop, plot: PlotFeed):
                train_detector(out, patches=patches, sequences=sequences, verifier_sequences=verifier_sequences,
                               params=params, windows=windows, progress=progress,
                               metrics=lambda name, fig: live_detector_figures(plot, name, fig))
                return _trained(out, "detector", plot, plot_detector_figures)
            return work, out

        from slicetrack.trainer.tracker import TrackerTrainingParams, train_tracker_model

        out = _required(self.trk_out, "model folder")
        sequences = self.trk_sequences.paths()
        if not sequences:
            raise ParameterError("train tracker: give at least one sequence folder with gt/")
        detector = self.trk_detector.path()
        reuse = self.trk_reuse.isChecked()
        params = TrackerTrainingParams(max_pass=self.trk_max_pass.value(), seed=self.trk_seed.value())

        def work(progress, should_stop, plot: PlotFeed):
            train_tracker_model(out, sequences=sequences, detector=detector, reuse_proposals=reuse, params=params,
                                progress=progress, metrics=lambda name, fig: live_tracker_figures(plot, name, fig))
            return _trained(out, "tracker", plot, plot_tracker_figures)
        return work, out

    def _show_result(self, r: dict) -> None:
        prov, out = r["provenance"], Path(r["out"])
        if r["mode"] == "detector":
            v = prov.get("validation") or {}
            text = (f"{out / 'detector'}: trained in {prov['trained_seconds']:.0f} s on "
                    f"{prov['examples']['positives']:,} positives, {prov['examples']['negatives']:,} negatives and "
                    f"{prov['mined_negatives']:,} mined")
            if v:
                text += (f"; held back {prov['held_out_frames']} frames: recall {v['recall']} at "
                         f"{v['false_per_frame']} false/frame")
            else:
                text += " (no held-back frames: no validation figures)"
        else:
            th, pos = prov["thresholds"], prov["positive_examples"]
            text = (f"{out / 'tracker'}: trained in {prov['seconds']:.0f} s on {len(prov['sequences'])} sequences; "
                    f"e0 {th['e0']:.2f} px, e1 {th['e1']:.3f}, e2 {th['e2']:.3f}, T {th['T']}; Positive SVM "
                    f"accuracy {pos['training_accuracy']}, Offline SVM accuracy "
                    f"{prov['offline_examples']['training_accuracy']}")
        self.panel.set_result_text(text)


# ---------------------------------------------------------------------- detect
_SLICING_STAGES = ("read", "bounds", "count", "fill", "write")
_LATER_STAGES = ("proposals", "tracking", "recovery")


def axis_stages(progress: Callable[[str, int, int], None], names: list[str]) -> Callable[[str, int, int], None]:
    """A progress callback naming each stage after its sequence (``"seq-x: proposals"``) when
    ``detect_cloud`` slices along several axes: it handles them in order, each slicing, then
    proposals, tracking and recovery, so a slicing stage after a later one starts the next axis.
    With one axis the stages pass unchanged."""
    if len(names) < 2:
        return progress
    state = {"k": 0, "last": None}

    def report(stage: str, done: int, total: int) -> None:
        if stage in _SLICING_STAGES and state["last"] in _LATER_STAGES:
            state["k"] = min(state["k"] + 1, len(names) - 1)
        state["last"] = stage
        progress(f"seq-{names[state['k']]}: {stage}", done, total)

    return report


class DetectDialog(_RunDialog):
    """Find the cylinders of a cloud (``slicetrack detect CLOUD -o OUT``).

    The form holds the slicing axes (z, x, y), interval, half-width, pixel and rendering, and the
    model (the shipped one by default). Progress is shown per stage (slicing, proposals, tracking,
    recovery, per axis when there are several); after a run the preview shows ``report.png``. A
    cancelled run leaves what it had already written in the output folder (finished sequence
    folders), never ``cylinders.json``.

    Parameters
    ----------
    cloud : Path, optional
        Pre-filled cloud file; the output folder defaults to ``CLOUD-detect`` beside it.
    parent : QWidget, optional
    output : Path, optional
        Pre-filled output folder.

    Signals
    -------
    outputReady(str)
        The detection output folder, after a successful run (open the review on it).
    """

    def __init__(self, cloud: str | Path | None = None, parent: QWidget | None = None, *,
                 output: str | Path | None = None) -> None:
        super().__init__("Detect cylinders", parent, what="detecting", preview=True)
        from slicetrack.detection.proposals import default_model_dir

        f = QFormLayout(self.options)
        self.cloud = PathField(str(cloud) if cloud else "", mode="file", caption="Point cloud",
                               filter="Point clouds (*.ply *.pcd *.las *.laz *.e57 *.xyz *.txt *.csv *.npy);;All (*)",
                               placeholder="PLY, PCD, LAS/LAZ, E57, XYZ/TXT/CSV or NPY")
        default_out = output or (Path(cloud).with_name(Path(cloud).stem + "-detect") if cloud else "")
        self.output = PathField(str(default_out), caption="Detection output folder")
        self._suggested = str(default_out)
        self.cloud.edit.textChanged.connect(self._cloud_changed)
        axes = QHBoxLayout()
        self.axis_boxes = {a: QCheckBox(a) for a in ("z", "x", "y")}
        for a, box in self.axis_boxes.items():
            box.setChecked(a == "z")
            axes.addWidget(box)
        axes.addStretch(1)
        axes_w = QWidget()
        axes_w.setLayout(axes)
        axes.setContentsMargins(0, 0, 0, 0)
        self.interval = _dspin(0.1, 0.001, 10.0, step=0.01, tip="distance between slices, m")
        self.half_width = _dspin(0.035, 0.0005, 5.0, step=0.005, tip="points within this of a slice plane, m")
        self.pixel = _dspin(0.01, 0.0005, 1.0, step=0.005)
        self.render = _render_combo()
        try:
            shipped = str(default_model_dir())
        except SlicetrackError:
            shipped = ""
        self.model = PathField(shipped, caption="Model folder (MODEL/detector, MODEL/tracker)",
                               placeholder="the shipped model")
        for label, widget in (("cloud", self.cloud), ("output folder", self.output), ("axes", axes_w),
                              ("interval (m)", self.interval), ("half-width (m)", self.half_width),
                              ("pixel (m)", self.pixel), ("render", self.render), ("model", self.model)):
            f.addRow(label, widget)

    def _cloud_changed(self, text: str) -> None:
        """Follow the cloud with ``CLOUD-detect`` while the output folder is empty or still the
        suggestion made from an earlier cloud text (never over a folder the user typed)."""
        current = self.output.text()
        if current and current != self._suggested:
            return
        p = Path(text.strip()) if text.strip() else None
        suggestion = str(p.with_name(p.stem + "-detect")) if p is not None and p.name else ""
        self._suggested = suggestion
        self.output.setText(suggestion)

    def axes(self) -> tuple[str, ...]:
        """The axes ticked, in the order z, x, y."""
        return tuple(a for a, box in self.axis_boxes.items() if box.isChecked())

    def _prepare(self):
        from slicetrack.detection.pipeline import DetectParams, axis_name, detect_cloud
        from slicetrack.slicing.params import RenderSpec, SliceParams

        cloud = _required(self.cloud, "cloud file")
        if not cloud.is_file():
            raise ParameterError(f"{cloud}: no such file")
        out = _required(self.output, "output folder")
        axes = self.axes()
        if not axes:
            raise ParameterError("tick at least one slicing axis")
        params = DetectParams(axes=axes, slicing=SliceParams(interval=self.interval.value(),
                                                             half_width=self.half_width.value(),
                                                             pixel=self.pixel.value(),
                                                             render=RenderSpec(mode=self.render.currentText())))
        model = self.model.path()
        names = [axis_name(a) for a in axes]

        def work(progress, should_stop):
            run = detect_cloud(cloud, out, model=model, params=params, progress=axis_stages(progress, names))
            return {"out": out, "cylinders": len(run.cylinders), "run": run.run, "timings": run.timings}
        return work, out

    def _show_result(self, r: dict) -> None:
        run = r["run"]
        seqs = "; ".join(f"seq-{name}: {c['frames']} frames, {c['proposals']:,} proposals, {c['tracks']} tracks, "
                         f"{c['fitted']} fitted" for name, c in run["sequences"].items())
        self.panel.set_result_text(f"{r['out']}: {r['cylinders']} cylinders from {run['input']['points']:,} points "
                                   f"in {r['timings']['total']:.1f} s ({seqs})")
        self.show_image(Path(r["out"]) / "report.png", "report.png")
