"""Screenshots of review mode for the README, taken under Xvfb.

    xvfb-run -a -s "-screen 0 1700x1000x24" env QT_QPA_PLATFORM=xcb .venv/bin/python docs/review_screenshots.py \
        --synthetic OUT --synthetic-truth scene.json --pump OUT --pump-truth datasets/pump_room/truth.json

Each ``OUT`` is a ``slicetrack detect`` output folder (without ``--synthetic`` the demo is detected
into a temporary folder). Writes ``docs/review_synthetic.png`` and ``docs/review_pump.png``: the
table, the slice view coloured by truth, the 3D dock with the cylinders and the selection, the
panel with the ratios against the truth.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from PySide6.QtCore import QSettings
from PySide6.QtWidgets import QApplication

from screenshots import settle          # docs/screenshots.py, beside this script

from slicetrack.cli import main as cli

DOCS = Path(__file__).resolve().parent


def shoot(app, out: Path, truth: Path | None, png: Path, *, colour: str, tmp: Path) -> None:
    from slicetrack.app.review import open_review
    from slicetrack.app.window import AnnotationWindow

    w = AnnotationWindow(settings=QSettings(str(tmp / f"{png.stem}.ini"), QSettings.Format.IniFormat))
    mode = open_review(w, out, truth=truth)
    r = mode.review
    w.resize(1700, 1000)
    w.show()
    w.show_3d()
    settle(app, 1.0)
    while mode._cloud is None:
        settle(app, 0.5)
    # the longest cylinder selected; a few decisions so the statuses show
    ids = sorted(r.ids(), key=lambda c: -r.cylinder(c).length)
    mode.select(ids[0])
    mode.set_colour_mode(colour)
    settle(app, 1.0)
    w.view3d.plotter.view_isometric()
    w.view3d.plotter.reset_camera()
    settle(app, 1.5)
    w.grab().save(str(png))
    w.close()
    print(png)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--synthetic", type=Path)
    ap.add_argument("--synthetic-truth", type=Path)
    ap.add_argument("--pump", type=Path)
    ap.add_argument("--pump-truth", type=Path)
    a = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp())
    app = QApplication(sys.argv[:1])
    syn, syn_truth = a.synthetic, a.synthetic_truth
    if syn is None:
        syn = tmp / "demo"
        cli(["demo", "-q", "-o", str(syn)])
        syn_truth = syn / "truth.json"
    shoot(app, syn, syn_truth, DOCS / "review_synthetic.png", colour="truth", tmp=tmp)
    if a.pump is not None:
        shoot(app, a.pump, a.pump_truth, DOCS / "review_pump.png", colour="truth", tmp=tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
