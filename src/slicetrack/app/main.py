"""Starting the desktop app: ``slicetrack annotate [SEQ | CLOUD]``."""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["run_annotate"]


def run_annotate(path: str | None = None) -> int:
    """Open the annotation window on a sequence folder (or empty) and run the event loop."""
    from PySide6.QtWidgets import QApplication

    from slicetrack.app.window import AnnotationWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("slicetrack")
    app.setOrganizationName("slicetrack")
    window = AnnotationWindow(Path(path) if path else None)
    window.show()
    return app.exec()
