"""Proposal detection on medium synthetic plants whose seeds the default model never saw (issue 5).

    .venv/bin/python benchmarks/bench_proposals.py [--model DIR] [--faithful DIR] [--seeds 12 777]
                                                    [--every 1] [--data DIR]

For each test plant (made here from its seed when missing: ``synth scene --preset medium`` and its
z sequence), the model runs on every ``every``-th slice down to a zero fern score, so one run gives
the figures at the model's threshold and the whole precision-recall curve:

* recall of the counting ingredients at IoU >= 0.5 for cylinders of radius >= 0.03 m, invariant and
  variant apart (target >= 0.97 each), and false proposals per frame (target <= 2);
* what each cascade stage lets through;
* throughput in frames/s and slice pixels/s, beside the exhaustive scan of all windows of the same
  sizes and shapes with the same cascade (timed on a crop, extrapolated to the slice by window count);
* the same for the faithful version (7.1 windows: square, >= 40 px, exhaustive) when ``--faithful``
  names a model trained with them (``scripts/train_default_model.py --faithful``).

Figures go to stdout and ``benchmarks/out/proposals.json``; curves to ``benchmarks/out/proposals-*.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "out"


def plant(data: Path, seed: int) -> Path:
    d = data / f"med{seed}"
    if not (d / "seq-z" / "gt" / "gt.txt").exists():
        for argv in (["synth", "scene", "--preset", "medium", "--seed", str(seed), "-o", str(d / "scene"), "-q"],
                     ["synth", "sequence", str(d / "scene"), "-o", str(d / "seq-z"), "-q"]):
            subprocess.run([sys.executable, "-m", "slicetrack.cli", *argv], check=True)
        (d / "scene" / "cloud.ply").unlink()
    return d / "seq-z"


def exhaustive_count(params, width: int, height: int) -> int:
    """Windows an exhaustive scan of these sizes and aspects places on a width x height slice."""
    from slicetrack.detection.windows import MIN_SIDE, _sizes

    n = 0
    for s in _sizes(params.min_size, min(params.max_size, max(width, height)), params.scale_step):
        for a in params.aspects:
            ww, wh = s * math.sqrt(a), s / math.sqrt(a)
            if ww > width or wh > height or min(ww, wh) < MIN_SIDE:
                continue
            sx, sy = max(1.0, params.shift * ww), max(1.0, params.shift * wh)
            n += (int((width - ww) / sx) + 1) * (int((height - wh) / sy) + 1)
    return n


def exhaustive_rate(detector, image: np.ndarray, crop: int = 160) -> float:
    """Seconds per window of the cascade scoring every window of an exhaustive scan of a crop
    (the busiest crop of the slice), with the detector's own window sizes and shapes."""
    from slicetrack.detection.cascade import CascadeDetector

    occ = (image > 0).astype(np.float64)
    integ = np.pad(occ.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    h, w = image.shape
    c = min(crop, h, w)
    ys, xs = np.arange(0, h - c + 1, c // 2), np.arange(0, w - c + 1, c // 2)
    counts = [(integ[y + c, x + c] - integ[y, x + c] - integ[y + c, x] + integ[y, x], y, x) for y in ys for x in xs]
    _, y, x = max(counts)
    sub = image[y:y + c, x:x + c]
    wp = replace(detector.windows, mode="exhaustive", snap=False, min_occupied=0, max_size=c)
    probe = CascadeDetector(detector.parts, detector.ferns, detector.orientation, thresholds=detector.thresholds,
                            windows=wp)
    t = time.perf_counter()
    s = probe.score_windows(sub, keep_all=True)
    dt = time.perf_counter() - t
    return dt / max(len(s["windows"]), 1)


def measure(label: str, model: Path, seqs: list[Path], every: int, out: Path) -> dict:
    from slicetrack.datasets.sequence import SequenceFolder
    from slicetrack.detection.proposals import propose_sequence, sequence_detector
    from slicetrack.evaluation.proposals import evaluate_sequence, plot_curve, sequence_truth

    rows = {}
    for seq in seqs:
        folder = SequenceFolder(seq)
        detector, _ = sequence_detector(folder, model)
        frames = list(range(1, folder.frames + 1, every))
        detector.detect(folder.read_image(frames[len(frames) // 2]))        # compile outside the timing
        truth = sequence_truth(folder)
        t = time.perf_counter()
        props, _ = propose_sequence(folder, detector, ferns_floor=0.0, frames=frames)
        dt = time.perf_counter() - t
        # the stage table (with the gt each stage still covers) in a second, untimed pass
        counting = {f: tr.boxes[(tr.flags == 1) & ~(tr.radius < 0.03)] for f, tr in truth.items()}
        _, stages = propose_sequence(folder, detector, frames=frames, truth=counting)
        ev = evaluate_sequence(truth, props, frames=frames)
        thr = detector.final_threshold
        big, every_r = ev.at(thr, min_radius=0.03), ev.at(thr)
        px = folder.info.width * folder.info.height
        per_window = exhaustive_rate(detector, folder.read_image(frames[len(frames) // 2]))
        n_exh = exhaustive_count(detector.windows, folder.info.width, folder.info.height)
        png = plot_curve(ev, out / f"proposals-{label}-{folder.path.parent.name}.png", threshold=thr,
                         title=f"{label} on {folder.path.parent.name}/{folder.path.name}")
        rows[str(seq)] = {
            "frames": len(frames), "seconds": round(dt, 2), "frames_per_s": round(len(frames) / dt, 3),
            "pixels_per_s": round(len(frames) * px / dt), "threshold": thr,
            "recall_r003": big["recall"], "recall_invariant_r003": big["recall_invariant"],
            "recall_variant_r003": big["recall_variant"], "gt_r003": big["gt"],
            "recall_all": every_r["recall"], "false_per_frame": big["false_per_frame"],
            "precision": big["precision"], "radius_bands": every_r["radius_bands"], "stages": stages,
            "exhaustive_windows_per_frame": n_exh, "exhaustive_s_per_frame": round(n_exh * per_window, 1),
            "speedup_vs_exhaustive": round(n_exh * per_window / (dt / len(frames)), 1), "curve": str(png)}
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="model folder (default: the shipped model)")
    ap.add_argument("--faithful", default=None, help="a model trained with the faithful 7.1 windows")
    ap.add_argument("--seeds", type=int, nargs="+", default=[12, 777])
    ap.add_argument("--every", type=int, default=1, help="every n-th slice")
    ap.add_argument("--data", default=str(ROOT / "datasets" / "generated"))
    args = ap.parse_args()
    from slicetrack.detection.proposals import default_model_dir

    OUT.mkdir(parents=True, exist_ok=True)
    seqs = [plant(Path(args.data), s) for s in args.seeds]
    report = {"ours": measure("ours", Path(args.model) if args.model else default_model_dir(), seqs, args.every, OUT)}
    if args.faithful:
        report["faithful"] = measure("faithful", Path(args.faithful), seqs, args.every, OUT)
    names = ("placed", "windows", "occupancy", "root", "parts", "ferns", "verifier", "nms", "strips", "strips kept",
             "rings", "proposals")
    covered = ("edges", "root", "parts", "ferns", "verifier", "nms", "proposals")
    for label, rows in report.items():
        print(f"\n== {label}")
        print(f"{'plant':<10}{'recall r>=.03':>14}{'invariant':>10}{'variant':>9}{'false/fr':>9}{'frames/s':>9}"
              f"{'Mpx/s':>8}{'vs exhaustive':>14}")
        for seq, r in rows.items():
            print(f"{Path(seq).parent.name:<10}{r['recall_r003']!s:>14}{r['recall_invariant_r003']!s:>10}"
                  f"{r['recall_variant_r003']!s:>9}{r['false_per_frame']:>9}{r['frames_per_s']:>9}"
                  f"{r['pixels_per_s'] / 1e6:>8.1f}{r['speedup_vs_exhaustive']:>13}x")
        for seq, r in rows.items():
            st = r["stages"]
            print(f"  {Path(seq).parent.name} stages per frame: " + ", ".join(
                f"{k} {st.get(k, 0) / r['frames']:,.0f}" for k in names if k in st)
                  + f"  (exhaustive scan: {r['exhaustive_windows_per_frame']:,} windows, "
                    f"{r['exhaustive_s_per_frame']} s a frame)")
            if st.get("gt"):
                print(f"  {Path(seq).parent.name} gt (r >= 0.03) still covered after: " + ", ".join(
                    f"{k} {st['covered_' + k] / st['gt']:.3f}" for k in covered if 'covered_' + k in st))
    (OUT / "proposals.json").write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
