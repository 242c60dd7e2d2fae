"""Running long work off the GUI thread, with progress and cancellation."""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable

from PySide6.QtCore import QObject, QRunnable, QThreadPool, Signal

__all__ = ["Job", "run_job"]


class _Signals(QObject):
    progress = Signal(str, int, int)
    finished = Signal(object)
    failed = Signal(str)


class Job(QRunnable):
    """``fn(progress=..., should_stop=...)`` on the global thread pool; results come back as signals.

    Attributes
    ----------
    signals.progress(stage, done, total), signals.finished(result), signals.failed(message)
    """

    def __init__(self, fn: Callable, **kwargs) -> None:
        super().__init__()
        self.fn, self.kwargs = fn, kwargs
        self.signals = _Signals()
        self._cancel = threading.Event()
        self.done = threading.Event()

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def run(self) -> None:
        try:
            result = self.fn(progress=lambda s, d, t: self.signals.progress.emit(s, int(d), int(t)),
                             should_stop=self._cancel.is_set, **self.kwargs)
        except Exception as exc:  # reported to the user, never swallowed
            self.signals.failed.emit(f"{exc}" if str(exc) else traceback.format_exc(limit=3))
        else:
            self.signals.finished.emit(result)
        finally:
            self.done.set()


def run_job(job: Job) -> Job:
    """Start a job on the global pool and return it."""
    QThreadPool.globalInstance().start(job)
    return job
