"""Annotation-window responsiveness (issue 4's targets), offscreen Qt.

    QT_QPA_PLATFORM=offscreen .venv/bin/python benchmarks/bench_annotate.py [--frames 500 --tracks 200]

A sequence of 4000 x 3000 slices (sparse rings, like real slices) with 200 tracks over 500 frames:
the time of a frame switch (image from the cache, composite, pixmap, boxes) stepping forward with
prefetch warm, random jumps (cold reads), with the overlay on, an edit (a box moved: command,
undo-stack push, redraw), and the document's per-frame look-up alone. Target: a frame switch under
50 ms. The baseline is a switch that decodes the PNG on the spot with no cache.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def make_sequence(root: Path, frames: int, tracks: int, w: int = 4000, h: int = 3000) -> Path:
    from slicetrack.annotator.commands import AddBox, UndoStack
    from slicetrack.annotator.model import Box, Document
    from slicetrack.annotator.storage import save_document
    from slicetrack.datasets.sequence import SeqInfo, write_seqinfo

    seq = root / "seq"
    (seq / "img1").mkdir(parents=True)
    write_seqinfo(seq / "seqinfo.ini", SeqInfo("bench", frames, w, h))
    rng = np.random.default_rng(0)
    centres = rng.uniform([100, 100], [w - 100, h - 100], (tracks, 2))
    radii = rng.uniform(3, 60, tracks)
    for f in range(1, frames + 1):
        img = np.zeros((h, w), np.uint8)
        for (cx, cy), r in zip(centres, radii):
            phi = rng.uniform(0, 2 * np.pi, int(6 * r))
            img[(cy + r * np.sin(phi)).astype(int), (cx + r * np.cos(phi)).astype(int)] = 200
        cv2.imwrite(str(seq / "img1" / f"{f:06d}.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    doc = Document(frames, w, h)
    stack = UndoStack(doc)
    for k, ((cx, cy), r) in enumerate(zip(centres, radii), start=1):
        for f in (1, frames // 2, frames):
            stack.push(AddBox(f, Box(cx - r + 1, cy - r + 1, 2 * r + 1, 2 * r + 1), track=k if f > 1 else None,
                              orientation="invariant"))
    save_document(doc, seq)
    return seq


def timed(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1000)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--tracks", type=int, default=200)
    args = ap.parse_args()
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    root = Path(tempfile.mkdtemp())
    t = time.perf_counter()
    seq = make_sequence(root, args.frames, args.tracks)
    print(f"made {args.frames} frames of 4000 x 3000 with {args.tracks} tracks in {time.perf_counter() - t:.1f} s")
    app = QApplication(sys.argv[:1])
    from slicetrack.annotator.commands import SetBox
    from slicetrack.app.window import AnnotationWindow
    from slicetrack.datasets.sequence import SequenceFolder

    t = time.perf_counter()
    w = AnnotationWindow(seq, settings=QSettings(str(root / "s.ini"), QSettings.Format.IniFormat))
    w.resize(1600, 1000)
    w.show()
    app.processEvents()
    print(f"open: {time.perf_counter() - t:.2f} s ({len(w.doc.tracks)} tracks)")

    def step():
        w.session.step(1)
        app.processEvents()

    for _ in range(5):           # warm the prefetch
        step()
        time.sleep(0.05)
    seq_steps = []
    for _ in range(60):
        seq_steps += timed(step, 1)
        time.sleep(0.03)         # a person holding D: the prefetch keeps up between key repeats
    rng = np.random.default_rng(1)

    def jump():
        w.session.go_to(int(rng.integers(1, args.frames + 1)))
        app.processEvents()

    jumps = timed(jump, 30)
    w.overlay_box.setChecked(True)
    overlay = []
    for _ in range(30):
        overlay += timed(step, 1)
        time.sleep(0.03)
    w.overlay_box.setChecked(False)
    tid = next(iter(w.doc.tracks))

    def edit():
        b = w.doc.track(tid).box_at(w.session.frame)
        if b is not None:
            w.push(SetBox(tid, w.session.frame, b[0].moved(1, 0)))
        app.processEvents()

    w.session.go_to(args.frames // 2)
    edits = timed(edit, 30)
    lookup = timed(lambda: w.doc.boxes_in(args.frames // 3), 200)
    folder = SequenceFolder(seq)
    baseline = timed(lambda: folder.read_image(int(rng.integers(1, args.frames + 1))), 20)
    w.close()

    def row(name, xs):
        print(f"{name:<40} median {statistics.median(xs):7.1f} ms   p95 {np.percentile(xs, 95):7.1f} ms")

    print()
    row("frame switch, stepping (prefetched)", seq_steps)
    row("frame switch, random jump (cold)", jumps)
    row("frame switch, stepping, overlay on", overlay)
    row("edit: move a box (command + redraw)", edits)
    row("document look-up of a frame's boxes", lookup)
    row("baseline: decode one PNG, no cache", baseline)
    ok = statistics.median(seq_steps) < 50 and np.percentile(seq_steps, 95) < 50
    print("target (frame switch under 50 ms):", "met" if ok else "NOT met")
    shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
