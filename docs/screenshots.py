"""Screenshots of the annotation window for the README, taken under Xvfb.

    xvfb-run -a -s "-screen 0 1700x1000x24" env QT_QPA_PLATFORM=xcb .venv/bin/python docs/screenshots.py

Writes docs/annotate.png (a labelled synthetic sequence with the 3D dock) and docs/annotate_lk.png
(template-tracker proposals waiting to be accepted).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import QSettings
from PySide6.QtWidgets import QApplication

from slicetrack.cli import main as cli

DOCS = Path(__file__).resolve().parent


def settle(app, seconds: float) -> None:
    end = time.time() + seconds
    while time.time() < end:
        app.processEvents()
        time.sleep(0.02)


def main() -> int:
    tmp = Path(tempfile.mkdtemp())
    cli(["synth", "scene", "--preset", "medium", "--seed", "3", "-o", str(tmp / "scene"), "-q"])
    cli(["synth", "sequence", str(tmp / "scene"), "-o", str(tmp / "seq"), "-q"])
    app = QApplication(sys.argv[:1])
    from slicetrack.app.window import AnnotationWindow

    w = AnnotationWindow(tmp / "seq", settings=QSettings(str(tmp / "s.ini"), QSettings.Format.IniFormat))
    w.resize(1700, 1000)
    w.show()
    gt = w.folder.read_gt()
    frames, counts = np.unique(gt.frame, return_counts=True)
    inv = [t.id for t in w.folder.read_tracks() if t.orientation == "invariant"]
    # a frame with many ingredients, several of them rings
    score = [(np.isin(gt.in_frame(f).ids, inv).sum(), c) for f, c in zip(frames, counts)]
    f = int(frames[int(np.argmax([a * 10 + b for a, b in score]))])
    w.session.go_to(f)
    w.session.select(int(gt.in_frame(f).ids[0]))
    w.overlay_box.setChecked(True)
    w.show_3d()
    settle(app, 6.0)
    w._update_3d()
    w.view3d.plotter.view_isometric()
    settle(app, 1.0)
    w.grab().save(str(DOCS / "annotate.png"))

    # LK proposals: a ring track, its boxes removed after its first frame, propagated forward
    track = next(t for t in inv if len(w.doc.track(t).frames()) >= 8)
    first = w.doc.track(track).frames()[0]
    from slicetrack.annotator.commands import EndTrackHere

    w.push(EndTrackHere(track, first))
    w.session.go_to(first)
    w.session.select(track)
    box = w.doc.track(track).box_at(first)[0]
    w.view.centerOn(box.left + box.width / 2, box.top + box.height / 2)
    w.view.zoom(4)
    w.view.centerOn(box.left + box.width / 2, box.top + box.height / 2)
    w.propagate(1)
    settle(app, 3.0)
    w.session.go_to(first + 3)
    settle(app, 0.5)
    w.grab().save(str(DOCS / "annotate_lk.png"))
    w.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
