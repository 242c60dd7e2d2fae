"""Opening a point cloud in the app: a dialog for the slicing parameters, slicing on a worker thread."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QDialog, QDialogButtonBox, QDoubleSpinBox, QFileDialog, QFormLayout, QHBoxLayout,
                               QLineEdit, QMessageBox, QProgressDialog, QPushButton, QWidget)

from slicetrack.app.workers import Job, run_job
from slicetrack.errors import SlicetrackError
from slicetrack.slicing.files import STAGE_NAMES
from slicetrack.slicing.params import SliceParams

__all__ = ["SliceDialog", "SlicingCancelled", "slicing_job", "start_slicing"]


class SlicingCancelled(SlicetrackError):
    """The user cancelled slicing (nothing was written)."""


def slicing_job(cloud: Path, out: Path, params: SliceParams) -> Job:
    """A job that slices ``cloud`` into ``out``; cancelling it aborts at the next progress step and
    the staged output is removed."""
    from slicetrack.slicing.files import slice_file

    def work(progress, should_stop):
        def report(stage, done, total):
            if should_stop():
                raise SlicingCancelled(f"{cloud}: slicing cancelled")
            progress(stage, done, total)

        path, result = slice_file(cloud, out, params=params, progress=report)
        return path

    return Job(work)


class SliceDialog(QDialog):
    """Slicing parameters (defaults of the paper's 7.1) and the output folder for a cloud."""

    def __init__(self, cloud: Path, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle(f"Slice {cloud.name}")
        self.cloud = Path(cloud)
        form = QFormLayout(self)
        self.axis = QLineEdit("z")
        self.axis.setToolTip("x, y, z or nx,ny,nz")
        self.interval = self._spin(0.1, 0.001, 10.0)
        self.half_width = self._spin(0.035, 0.0005, 5.0)
        self.pixel = self._spin(0.01, 0.0005, 1.0)
        self.output = QLineEdit(str(self.cloud.with_name(self.cloud.stem + "-seq-z")))
        browse = QPushButton("…")
        browse.clicked.connect(self._browse)
        row = QHBoxLayout()
        row.addWidget(self.output)
        row.addWidget(browse)
        form.addRow("axis", self.axis)
        form.addRow("interval (m)", self.interval)
        form.addRow("half-width (m)", self.half_width)
        form.addRow("pixel (m)", self.pixel)
        form.addRow("sequence folder", row)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel)
        buttons.accepted.connect(self._accept)
        buttons.rejected.connect(self.reject)
        form.addRow(buttons)
        self.axis.textChanged.connect(lambda t: self.output.setText(
            str(self.cloud.with_name(f"{self.cloud.stem}-seq-{t.strip() if t.strip() in 'xyz' else 'axis'}"))))

    @staticmethod
    def _spin(value: float, lo: float, hi: float) -> QDoubleSpinBox:
        s = QDoubleSpinBox()
        s.setDecimals(4)
        s.setRange(lo, hi)
        s.setSingleStep(lo * 10)
        s.setValue(value)
        return s

    def _browse(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Sequence folder parent", str(self.cloud.parent))
        if path:
            self.output.setText(str(Path(path) / Path(self.output.text()).name))

    def params(self) -> SliceParams:
        """The parameters entered (raises ParameterError when they are impossible)."""
        return SliceParams(axis=self.axis.text().strip(), interval=self.interval.value(),
                           half_width=self.half_width.value(), pixel=self.pixel.value())

    def _accept(self) -> None:
        try:
            self.params()
        except SlicetrackError as exc:
            QMessageBox.warning(self, "Slicing parameters", str(exc))
            return
        self.accept()


def start_slicing(parent: QWidget, cloud: Path, out: Path, params: SliceParams, on_done) -> Job:
    """Run a slicing job with a progress dialog (cancellable); ``on_done(path)`` when it succeeds."""
    job = slicing_job(cloud, out, params)
    dlg = QProgressDialog(f"Slicing {cloud.name}…", "Cancel", 0, 100, parent)
    dlg.setWindowModality(Qt.WindowModality.WindowModal)
    dlg.setMinimumDuration(0)
    def progress(stage, done, total):
        dlg.setLabelText(f"{STAGE_NAMES.get(stage, stage)} {cloud.name}…")
        dlg.setValue(int(100 * done / max(total, 1)))

    def finished(path):
        dlg.close()
        on_done(path)

    def failed(message):
        dlg.close()
        if not job.cancelled:
            QMessageBox.warning(parent, "Slicing failed", message)

    job.signals.progress.connect(progress)
    job.signals.finished.connect(finished)
    job.signals.failed.connect(failed)
    dlg.canceled.connect(job.cancel)
    run_job(job)
    parent._slicing = (job, dlg)   # kept alive with the window
    return job

