"""A panel that runs one long job on a worker thread: progress per stage, elapsed time, Cancel, the
outcome, and an optional live plot area the job can feed.

The job is any ``fn(progress=..., should_stop=..., **kwargs)`` (the :class:`~slicetrack.app.workers.Job`
contract). :meth:`JobPanel.start` wraps its ``progress`` callback so that, once the user has pressed
Cancel, the next progress report raises :class:`JobCancelled`: the library code unwinds (staged output
folders are removed by their writers) and the panel says "cancelled" instead of showing a failure.
A job started with a plot area gets a ``plot=`` keyword argument, a :class:`PlotFeed`, whose methods
may be called from the worker thread; what they send is drawn on the GUI thread.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from PySide6.QtCore import QElapsedTimer, QObject, Qt, QTimer, Signal
from PySide6.QtWidgets import (QGridLayout, QHBoxLayout, QLabel, QProgressBar, QPushButton, QScrollArea,
                               QSizePolicy, QVBoxLayout, QWidget)

from slicetrack.app.workers import Job, run_job
from slicetrack.errors import SlicetrackError

__all__ = ["JobCancelled", "cancellable", "PlotFeed", "PlotArea", "JobPanel", "STAGE_LABELS", "stage_label"]

#: How the stages reported by the library are called on screen (others are shown as they come).
STAGE_LABELS = {
    "read": "reading", "bounds": "bounds", "count": "counting", "fill": "slicing", "write": "writing frames",
    "scan": "scanning", "truth": "ground truth", "cylinders": "cylinders", "negatives": "negatives",
    "patches": "patch folders", "examples": "examples", "calibrating": "calibrating", "verifier": "verifier",
    "thresholds": "thresholds", "proposals": "proposals", "tracking": "tracking", "recovery": "recovery",
}


def stage_label(stage: str) -> str:
    """The on-screen name of a progress stage (``"fill"`` is "slicing"; unknown names stay as they are)."""
    head, sep, tail = stage.rpartition(": ")
    if sep:
        return f"{head}: {STAGE_LABELS.get(tail, tail)}"
    return STAGE_LABELS.get(stage, stage)


class JobCancelled(SlicetrackError):
    """The user cancelled a running job (raised from inside its progress callback)."""


def cancellable(progress: Callable[[str, int, int], None], should_stop: Callable[[], bool], *,
                what: str = "job") -> Callable[[str, int, int], None]:
    """A ``progress(stage, done, total)`` callback that raises :class:`JobCancelled` once
    ``should_stop()`` is true, else forwards to ``progress``.

    Parameters
    ----------
    progress : callable
        The callback to forward to.
    should_stop : callable
        Returns True once the user asked to stop.
    what : str
        Named in the exception's message.
    """
    def report(stage: str, done: int, total: int) -> None:
        if should_stop():
            raise JobCancelled(f"{what}: cancelled during {stage_label(stage)}")
        progress(stage, done, total)

    return report


# ---------------------------------------------------------------------- plots
class PlotFeed(QObject):
    """What a job sends to a :class:`PlotArea`; every method may be called from the worker thread.

    A plot is named by ``plot`` (one set of axes each, side by side, in the order they first appear);
    a series by ``series`` within it (its legend entry).
    """

    _axes = Signal(str, str, str, str, bool)
    _point = Signal(str, str, float, float, str)
    _curve = Signal(str, str, object, object, str)

    def axes(self, plot: str, *, title: str = "", xlabel: str = "", ylabel: str = "", logy: bool = False) -> None:
        """Title, axis labels and y scale of ``plot`` (creating it)."""
        self._axes.emit(plot, title, xlabel, ylabel, bool(logy))

    def point(self, plot: str, series: str, x: float, y: float, *, kind: str = "line") -> None:
        """Append the point ``(x, y)`` to a series (a live curve)."""
        self._point.emit(plot, series, float(x), float(y), kind)

    def curve(self, plot: str, series: str, xs: Sequence[float], ys: Sequence[float], *,
              kind: str = "line") -> None:
        """Replace a whole series. ``kind``: ``"line"``, ``"marker"`` (points only) or ``"bar"``
        (``xs`` are then the bars' names)."""
        self._curve.emit(plot, series, list(xs), [float(y) for y in ys], kind)


class PlotArea(QWidget):
    """A matplotlib canvas drawing what a :class:`PlotFeed` sends (redraws are batched).

    Attributes
    ----------
    feed : PlotFeed
    data : dict
        ``{plot: {"title", "xlabel", "ylabel", "series": {name: {"x": [...], "y": [...], "kind"}}}}``,
        what is drawn (plain data: tests and callers read it).
    """

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
        from matplotlib.figure import Figure

        self.figure = Figure(figsize=(6.0, 4.5), dpi=90, layout="constrained")
        self.canvas = FigureCanvasQTAgg(self.figure)
        self.canvas.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.canvas.setMinimumSize(480, 360)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.canvas)
        self.data: dict[str, dict[str, Any]] = {}
        self.feed = PlotFeed(self)
        self.feed._axes.connect(self._on_axes)
        self.feed._point.connect(self._on_point)
        self.feed._curve.connect(self._on_curve)
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(150)
        self._timer.timeout.connect(self.redraw)
        self.redraw()

    def clear(self) -> None:
        """Forget every plot."""
        self.data.clear()
        self.redraw()

    def _plot(self, name: str) -> dict[str, Any]:
        return self.data.setdefault(name, {"title": name, "xlabel": "", "ylabel": "", "logy": False, "series": {}})

    def _on_axes(self, plot: str, title: str, xlabel: str, ylabel: str, logy: bool) -> None:
        p = self._plot(plot)
        p.update(title=title or plot, xlabel=xlabel, ylabel=ylabel, logy=logy)
        self._timer.start()

    def _on_point(self, plot: str, series: str, x: float, y: float, kind: str) -> None:
        s = self._plot(plot)["series"].setdefault(series, {"x": [], "y": [], "kind": kind})
        s["x"].append(x)
        s["y"].append(y)
        self._timer.start()

    def _on_curve(self, plot: str, series: str, xs: list, ys: list, kind: str) -> None:
        self._plot(plot)["series"][series] = {"x": list(xs), "y": list(ys), "kind": kind}
        self._timer.start()

    def redraw(self) -> None:
        """Draw every plot now."""
        import numpy as np

        self.figure.clear()
        if not self.data:
            ax = self.figure.add_subplot(1, 1, 1)
            ax.set_axis_off()
            ax.text(0.5, 0.5, "no figures yet", ha="center", va="center", color="0.5")
            self.canvas.draw_idle()
            return
        n = len(self.data)
        cols = min(n, 2)
        axes = self.figure.subplots((n + cols - 1) // cols, cols, squeeze=False).ravel()
        for ax in axes[n:]:
            ax.set_axis_off()
        for ax, (name, p) in zip(axes, self.data.items()):
            ax.set_title(p["title"], fontsize=9)
            ax.set_xlabel(p["xlabel"], fontsize=8)
            ax.set_ylabel(p["ylabel"], fontsize=8)
            ax.tick_params(labelsize=7)
            bars = [(k, s) for k, s in p["series"].items() if s["kind"] == "bar"]
            for k, s in p["series"].items():
                if s["kind"] == "line":
                    # a live curve of one point so far is still seen
                    ax.plot(s["x"], s["y"], "-" if len(s["x"]) > 1 else "o", lw=1.3, ms=5, label=k)
                elif s["kind"] == "marker":
                    ax.plot(s["x"], s["y"], "o", ms=6, label=k)
            if bars:
                names = list(dict.fromkeys(str(x) for _, s in bars for x in s["x"]))
                width = 0.8 / len(bars)
                for j, (k, s) in enumerate(bars):
                    pos = [names.index(str(x)) + (j - (len(bars) - 1) / 2) * width for x in s["x"]]
                    ax.bar(pos, s["y"], width=width, label=k)
                ax.set_xticks(np.arange(len(names)), names, fontsize=7, rotation=30 if len(names) > 3 else 0,
                              ha="right" if len(names) > 3 else "center")
                top = max((max(s["y"], default=0) for _, s in bars), default=0)
                if not p["logy"]:
                    ax.set_ylim(0, top * 1.1 if top > 0 else 1)
            if p["logy"]:
                ax.set_yscale("log")
            if p["series"]:
                ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
        self.canvas.draw_idle()


# ---------------------------------------------------------------------- the panel
class _StageRow:
    def __init__(self, grid: QGridLayout, row: int, stage: str) -> None:
        self.label = QLabel(stage_label(stage))
        self.bar = QProgressBar()
        self.bar.setRange(0, 1)
        self.bar.setValue(0)
        self.bar.setTextVisible(False)
        self.count = QLabel("")
        self.count.setAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        self.count.setMinimumWidth(90)
        grid.addWidget(self.label, row, 0)
        grid.addWidget(self.bar, row, 1)
        grid.addWidget(self.count, row, 2)

    def set(self, done: int, total: int) -> None:
        total = max(int(total), 1)
        self.bar.setRange(0, total)
        self.bar.setValue(min(max(int(done), 0), total))
        self.count.setText(f"{int(done):,} / {int(total):,}")


class JobPanel(QWidget):
    """Runs one job at a time and shows its progress, one row per stage as stages appear.

    Parameters
    ----------
    plots : bool
        Give the panel a :class:`PlotArea` (``self.plot_area``); jobs then get ``plot=`` a
        :class:`PlotFeed`.
    what : str
        Named in the status line and the cancellation message ("synthesising", "training"...).

    Signals
    -------
    succeeded(result)
        The job returned ``result``.
    failed(message)
        The job raised; ``message`` is its one line.
    cancelled()
        The job stopped because the user cancelled it.
    ended(state)
        After each of the three, with ``state`` in {"finished", "failed", "cancelled"}.

    Attributes
    ----------
    state : str
        ``"idle"``, ``"running"``, ``"finished"``, ``"failed"`` or ``"cancelled"``.
    result : object
        What the last job returned (None unless it finished).
    message : str
        The status line's text.
    stages : dict of str to _StageRow
        The rows shown, by stage name as the job reported it.
    """

    succeeded = Signal(object)
    failed = Signal(str)
    cancelled = Signal()
    ended = Signal(str)

    def __init__(self, parent: QWidget | None = None, *, plots: bool = False, what: str = "job") -> None:
        super().__init__(parent)
        self.what = what
        self.state = "idle"
        self.result: Any = None
        self.message = ""
        self.job: Job | None = None
        self.stages: dict[str, _StageRow] = {}
        self.history: list[tuple[str, int, int]] = []

        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self._rows = QWidget()
        self._grid = QGridLayout(self._rows)
        self._grid.setContentsMargins(4, 4, 4, 4)
        self._grid.setColumnStretch(1, 1)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setWidget(self._rows)
        scroll.setMinimumHeight(90)
        scroll.setMaximumHeight(170)
        self._scroll = scroll
        lay.addWidget(scroll)

        line = QHBoxLayout()
        self.status = QLabel("ready")
        self.status.setWordWrap(True)
        self.status.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.status.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Preferred)
        self.elapsed = QLabel("")
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(self.cancel)
        line.addWidget(self.status, 1)
        line.addWidget(self.elapsed)
        line.addWidget(self.cancel_button)
        lay.addLayout(line)

        self.plot_area: PlotArea | None = None
        if plots:
            self.plot_area = PlotArea(self)
            lay.addWidget(self.plot_area, 1)

        self._clock = QElapsedTimer()
        self._tick = QTimer(self)
        self._tick.setInterval(200)
        self._tick.timeout.connect(self._show_elapsed)

    # ------------------------------------------------------------------ running
    @property
    def running(self) -> bool:
        return self.state == "running"

    def start(self, fn: Callable[..., Any], **kwargs: Any) -> Job:
        """Run ``fn(progress=..., should_stop=..., [plot=...,] **kwargs)`` on the thread pool.

        Raises
        ------
        RuntimeError
            A job is already running in this panel.
        """
        if self.running:
            raise RuntimeError("a job is already running in this panel")
        self._reset()
        if self.plot_area is not None:
            kwargs["plot"] = self.plot_area.feed
        what = self.what

        def work(progress, should_stop, **kw):
            try:
                return fn(progress=cancellable(progress, should_stop, what=what), should_stop=should_stop, **kw)
            except JobCancelled:
                return _CANCELLED

        job = Job(work, **kwargs)
        job.signals.progress.connect(self._on_progress)
        job.signals.finished.connect(self._on_finished)
        job.signals.failed.connect(self._on_failed)
        self.job = job
        self.state = "running"
        self._set_status(f"{what}…")
        self.cancel_button.setEnabled(True)
        self._clock.start()
        self._tick.start()
        self._show_elapsed()
        run_job(job)
        return job

    def cancel(self) -> None:
        """Ask the running job to stop (at its next progress report)."""
        if self.running and self.job is not None:
            self.job.cancel()
            self.cancel_button.setEnabled(False)
            self._set_status("cancelling…")

    def show_error(self, message: str) -> None:
        """Show a problem found before any job started (bad options) in the status line."""
        self._set_status(message, colour="#b00020")

    def set_result_text(self, text: str) -> None:
        """Replace the status line after a job finished (a summary of what it made)."""
        self._set_status(text)

    # ------------------------------------------------------------------ internals
    def _reset(self) -> None:
        for row in self.stages.values():
            for w in (row.label, row.bar, row.count):
                self._grid.removeWidget(w)
                w.deleteLater()
        self.stages.clear()
        self.history.clear()
        self.result = None
        if self.plot_area is not None:
            self.plot_area.clear()

    def _set_status(self, text: str, *, colour: str | None = None) -> None:
        self.message = text
        self.status.setText(text)
        self.status.setStyleSheet(f"color: {colour};" if colour else "")

    def _show_elapsed(self) -> None:
        if self._clock.isValid():
            s = self._clock.elapsed() / 1000.0
            self.elapsed.setText(f"{int(s // 60)}:{s % 60:04.1f}" if s >= 60 else f"{s:.1f} s")

    def _on_progress(self, stage: str, done: int, total: int) -> None:
        if self.state != "running":
            return
        self.history.append((stage, done, total))
        row = self.stages.get(stage)
        if row is None:
            row = self.stages[stage] = _StageRow(self._grid, len(self.stages), stage)
            QTimer.singleShot(0, lambda: self._scroll.ensureWidgetVisible(row.bar))
        row.set(done, total)
        if not self.job or not self.job.cancelled:
            self._set_status(f"{self.what}: {stage_label(stage)}")

    def _end(self, state: str) -> None:
        self.state = state
        self._tick.stop()
        self._show_elapsed()
        self.cancel_button.setEnabled(False)

    def _on_finished(self, result: Any) -> None:
        if result is _CANCELLED:
            self._cancelled()
            return
        self.result = result
        for row in self.stages.values():      # a stage another one followed has ended
            row.bar.setValue(row.bar.maximum())
        self._end("finished")
        late = " (it ended before the cancel took effect)" if self.job is not None and self.job.cancelled else ""
        self._set_status(f"{self.what}: finished{late}", colour="#1b5e20")
        self.succeeded.emit(result)
        self.ended.emit("finished")

    def _on_failed(self, message: str) -> None:
        if self.job is not None and self.job.cancelled:
            self._cancelled()       # whatever the library raised while unwinding a cancel
            return
        self._end("failed")
        self._set_status(f"{self.what} failed: {message}", colour="#b00020")
        self.failed.emit(message)
        self.ended.emit("failed")

    def _cancelled(self) -> None:
        self._end("cancelled")
        self._set_status(f"{self.what}: cancelled", colour="#8a6d00")
        self.cancelled.emit()
        self.ended.emit("cancelled")


class _Cancelled:
    def __repr__(self) -> str:
        return "<cancelled>"


_CANCELLED = _Cancelled()
