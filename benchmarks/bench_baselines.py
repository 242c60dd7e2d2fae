"""The baselines on synthetic scenes: the plain floor (z; x+y+z) and CGAL's Efficient RANSAC.

    .venv/bin/python benchmarks/bench_baselines.py DIR [DIR ...] [--methods floor-z floor-xyz ransac]
                                                   [--json OUT] [--report] [--save DIR]

``DIR`` is a synthetic scene folder (``DIR/cloud.ply`` + ``DIR/scene.json``, DESIGN.md section 3),
e.g. from ``slicetrack synth scene --preset small --seed 3 -o /tmp/bl_small``. Per scene and method,
one line: detections, strict recall (truth crossing >= 4 frames of 0.1 m), recall over every truth
cylinder, precision (strict scope and all), seconds of detection (file reading excluded; it is
printed once per scene) and seconds per 1e5 points.

The strict set is the same for every method: the truth cylinders crossing >= 4 frames along the best
of x, y and z (``--strict-axes``), so the methods are compared on one truth set; ``strict_own`` is
the strict recall with the method's own slicing axes (z only for ``floor-z``: what a z slicer can
be asked to find; x, y, z for the axis-free RANSAC).

DESIGN.md section 5: the plain floor reaches recall 0.47-0.50 with z slices only and 0.75-0.86 with
x, y and z slices at precision 0.56-0.90 and about 1 s per 0.7 M points; a scene on which it scores
far above that is too easy. Efficient RANSAC needs the ``cgal`` package; without it the method is
skipped with a note.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from baselines.efficient_ransac import efficient_ransac  # noqa: E402
from baselines.plain_floor import plain_floor  # noqa: E402

METHODS = ("floor-z", "floor-xyz", "ransac")
_OWN_AXES = {"floor-z": ("z",), "floor-xyz": ("x", "y", "z"), "ransac": ("x", "y", "z")}


def run_method(name: str, cloud: Any, stats: dict) -> list:
    """Detections of one method (raises ImportError for RANSAC without cgal)."""
    if name == "floor-z":
        return plain_floor(cloud, axes="z", stats=stats)
    if name == "floor-xyz":
        return plain_floor(cloud, axes="xyz", stats=stats)
    if name == "ransac":
        return efficient_ransac(cloud, stats=stats)
    raise ValueError(f"unknown method {name!r} (known: {', '.join(METHODS)})")


def _r(v: float) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else round(float(v), 4)


def _f(v: float | None) -> str:
    return "    -" if v is None else f"{v:5.3f}"


def bench_scene(scene: Path, methods: list[str], strict_axes: tuple[str, ...], report: bool,
                save: Path | None) -> dict[str, Any]:
    from slicetrack.datasets.clouds import read_cloud
    from slicetrack.datasets.cylinders_file import read_truth_cylinders, write_cylinders_json
    from slicetrack.evaluation.cylinders import evaluate_cylinders, format_report
    from slicetrack.geometry.cylinders import Cylinder

    t = time.perf_counter()
    cloud = read_cloud(scene / "cloud.ply")
    t_read = time.perf_counter() - t
    truth = [Cylinder.from_json(r) for r in read_truth_cylinders(scene)]
    n = len(cloud.xyz)
    print(f"\n{scene}: {n:,} points (read in {t_read:.2f} s), {len(truth)} truth cylinders")
    print(f"{'method':10s}{'det':>5s}{'strict_R':>10s}{'strict_own':>11s}{'all_R':>7s}{'P_strict':>9s}"
          f"{'P_all':>7s}{'s':>8s}{'s/1e5':>8s}")
    out: dict[str, Any] = {"scene": str(scene), "points": n, "read_s": round(t_read, 3),
                           "truth": len(truth), "methods": {}}
    for name in methods:
        stats: dict = {}
        t = time.perf_counter()
        try:
            det = run_method(name, cloud, stats)
        except ImportError as exc:
            print(f"{name:10s} skipped: {exc}")
            out["methods"][name] = {"skipped": str(exc)}
            continue
        dt = time.perf_counter() - t
        ev = evaluate_cylinders(det, truth, slicing_axes=list(strict_axes))
        own = evaluate_cylinders(det, truth, slicing_axes=list(_OWN_AXES[name]))
        row = {"detected": len(det), "strict_recall": _r(ev.strict.total.recall),
               "strict_recall_own_axes": _r(own.strict.total.recall), "all_recall": _r(ev.all.total.recall),
               "strict_precision": _r(ev.strict.total.precision), "all_precision": _r(ev.all.total.precision),
               "seconds": round(dt, 3), "seconds_per_1e5": round(dt / n * 1e5, 4), "stats": stats,
               "evaluation": ev.as_dict(), "evaluation_own_axes": own.as_dict()}
        out["methods"][name] = row
        print(f"{name:10s}{len(det):5d}{_f(row['strict_recall']):>10s}{_f(row['strict_recall_own_axes']):>11s}"
              f"{_f(row['all_recall']):>7s}{_f(row['strict_precision']):>9s}{_f(row['all_precision']):>7s}"
              f"{dt:8.2f}{row['seconds_per_1e5']:8.3f}")
        if report:
            print(format_report(ev))
        if save is not None:
            d = save / scene.name / name
            d.mkdir(parents=True, exist_ok=True)
            write_cylinders_json(d / "cylinders.json", det, meta={"method": name, "scene": str(scene)})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+", type=Path, help="synthetic scene folders (cloud.ply + scene.json)")
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--strict-axes", default="xyz", help="axes of the common strict truth set (default xyz)")
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--report", action="store_true", help="print the full evaluation table per method")
    ap.add_argument("--save", type=Path, help="write each method's cylinders.json under DIR/scene/method/")
    args = ap.parse_args(argv)
    for s in args.scenes:
        if not ((s / "cloud.ply").is_file() and (s / "scene.json").is_file()):
            print(f"{s}: not a synthetic scene folder (needs cloud.ply and scene.json)", file=sys.stderr)
            return 2
    axes = tuple(args.strict_axes) if all(c in "xyz" for c in args.strict_axes) else (args.strict_axes,)
    results = [bench_scene(s, args.methods, axes, args.report, args.save) for s in args.scenes]
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"scenes": results}, indent=1))
        print(f"\nfigures: {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
