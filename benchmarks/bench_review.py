"""Review mode's speed targets (issue 7): selection under 100 ms, the 3D view interactive at 100 M points.

    xvfb-run -a -s "-screen 0 1600x1000x24" env QT_QPA_PLATFORM=xcb .venv/bin/python benchmarks/bench_review.py \
        [--out DETECT_OUTPUT] [--points 100000000] [--cylinders 1000]

Prints, for a detection output (the demo when none is given):

- selection: time from selecting a cylinder to every view updated (table row, slice view at its
  frame with its track selected, 3D outline), median and worst over all cylinders;
- cloud: reading ``labels.ply``, and showing a cloud of ``--points`` points (the output's cloud
  tiled up to that size, in memory) decimated to the display budget;
- rendering: the time of one render (what rotating the view costs) with the decimated cloud and
  ``--cylinders`` cylinders in one actor, against the baseline of one actor per cylinder, in the
  same process.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def settle(app, seconds: float) -> None:
    end = time.time() + seconds
    while time.time() < end:
        app.processEvents()
        time.sleep(0.01)


def render_ms(plotter, n: int = 8) -> float:
    times = []
    for k in range(n):
        plotter.camera.azimuth = plotter.camera.azimuth + 7
        t = time.perf_counter()
        plotter.render()
        times.append(time.perf_counter() - t)
    return float(np.median(times)) * 1000


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="a `slicetrack detect` output folder (default: the demo's)")
    ap.add_argument("--points", type=int, default=100_000_000)
    ap.add_argument("--cylinders", type=int, default=1000)
    a = ap.parse_args(argv)
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from slicetrack.app.review import open_review
    from slicetrack.app.view3d import MAX_DISPLAY_POINTS
    from slicetrack.app.window import AnnotationWindow
    from slicetrack.cli import main as cli

    tmp = Path(tempfile.mkdtemp())
    out = a.out
    if out is None:
        out = tmp / "demo"
        cli(["demo", "-q", "-o", str(out)])
    app = QApplication(sys.argv[:1])
    w = AnnotationWindow(settings=QSettings(str(tmp / "s.ini"), QSettings.Format.IniFormat))
    mode = open_review(w, out)
    w.resize(1600, 1000)
    w.show()
    t = time.perf_counter()
    w.show_3d()
    while mode._cloud is None:
        settle(app, 0.05)
    read_s = time.perf_counter() - t
    n_cloud = len(mode._cloud[0])
    print(f"output {out}: {len(mode.review.entries)} cylinders, {n_cloud:,} points; labels.ply read and shown "
          f"in {read_s:.2f} s ({mode.display_points:,} points drawn, {mode.display_render_ms:.0f} ms per render)")

    # ---------------------------------------------------------------- selection
    ids = mode.review.ids()
    times, views2d, renders = [], [], []
    for cid in ids + ids[::-1]:
        t = time.perf_counter()
        mode.select(cid)
        views2d.append(mode.last_select_ms)
        app.processEvents()                    # the one render the selection scheduled
        times.append((time.perf_counter() - t) * 1000)
        renders.append(w.view3d.last_render_ms)
    times, views2d, renders = np.array(times), np.array(views2d), np.array(renders)
    slow = np.argsort(-times)[:3]
    print("slowest selections (total / views / render ms): "
          + ", ".join(f"{times[i]:.0f} / {views2d[i]:.0f} / {renders[i]:.0f}" for i in slow))
    caps = w.view3d.plotter.ren_win.ReportCapabilities()
    gl = next((ln.split(":", 1)[1].strip() for ln in caps.splitlines() if "OpenGL renderer string" in ln), "?")
    print(f"selection, every view updated: median {np.median(times):.1f} ms, worst {times.max():.1f} ms over "
          f"{len(times)} selections (target < 100 ms); of it the table, the slice view and the 3D scene "
          f"median {np.median(views2d):.1f} ms, worst {views2d.max():.1f} ms, and the 3D render median "
          f"{np.median(renders):.1f} ms (OpenGL: {gl})")

    # ---------------------------------------------------------------- a cloud of --points points
    xyz, labels = mode._cloud
    reps = int(np.ceil(a.points / len(xyz)))
    span = np.ptp(xyz, axis=0)
    t = time.perf_counter()
    # a scan reps times as dense: each copy of the cloud jittered by 5 mm, on the same footprint
    jitter = np.random.default_rng(1)
    big = np.concatenate([xyz + (jitter.normal(0, 0.005, (1, 3)).astype(np.float32) if k else 0)
                          for k in range(reps)])
    big = big[:a.points]
    big_labels = np.tile(labels, reps)[:a.points]
    make_s = time.perf_counter() - t
    mode._cloud = (big, big_labels)
    t = time.perf_counter()
    mode._show_cloud()
    show_s = time.perf_counter() - t
    print(f"cloud of {len(big):,} points ({big.nbytes / 1e9:.1f} GB xyz, built in {make_s:.1f} s): decimated to "
          f"{mode.display_points:,} (budget {MAX_DISPLAY_POINTS:,}, then {mode.RENDER_BUDGET_MS:.0f} ms per render: "
          f"{mode.display_render_ms:.0f} ms) and shown in {show_s:.2f} s")
    del big, big_labels

    # ---------------------------------------------------------------- rendering: one actor against one per cylinder
    v = w.view3d
    rng = np.random.default_rng(0)
    lo = v.offset
    hi = lo + span
    n = a.cylinders
    p0 = rng.uniform(lo, hi, (n, 3))
    p1 = p0 + rng.normal(size=(n, 3)) * 2.0
    r = rng.uniform(0.02, 0.3, n)
    rgb = rng.integers(0, 255, (n, 3)).astype(np.uint8)
    v.set_cylinders(p0, p1, r, rgb)
    v.plotter.reset_camera()
    app.processEvents()
    one = render_ms(v.plotter)
    v.clear("cylinders")
    for k in range(n):
        v.set_cylinders(p0[k:k + 1], p1[k:k + 1], r[k:k + 1], rgb[k:k + 1], name=f"base{k}")
    app.processEvents()
    many = render_ms(v.plotter)
    print(f"render with the decimated cloud and {n} cylinders: one actor {one:.0f} ms per frame "
          f"({1000 / one:.1f} fps); baseline one actor per cylinder {many:.0f} ms ({1000 / many:.1f} fps): "
          f"{many / one:.1f}x")
    w.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
