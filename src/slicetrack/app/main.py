"""Starting the desktop app: ``slicetrack annotate [SEQ | CLOUD]``."""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["run_annotate", "run_review"]


def run_annotate(path: str | None = None) -> int:
    """Open the annotation window on a sequence folder, or on a cloud (the slicing dialog comes up
    first and slicing runs on a worker thread), or empty; run the event loop."""
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    from slicetrack.app.window import AnnotationWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("slicetrack")
    app.setOrganizationName("slicetrack")
    p = Path(path) if path else None
    window = AnnotationWindow(p if p is not None and p.is_dir() else None)
    window.show()
    if p is not None and p.is_file():
        QTimer.singleShot(0, lambda: window.ask_slice_cloud(p))
    return app.exec()


def run_review(out: str | Path, *, truth: str | Path | None = None) -> int:
    """Open the window in review mode on a detection output folder; run the event loop."""
    from PySide6.QtWidgets import QApplication

    from slicetrack.app.review import open_review
    from slicetrack.app.window import AnnotationWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("slicetrack")
    app.setOrganizationName("slicetrack")
    window = AnnotationWindow()
    open_review(window, out, truth=truth)
    window.show()
    return app.exec()
