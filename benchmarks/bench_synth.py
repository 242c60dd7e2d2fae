"""Synthetic-plant generation speed and memory, per preset (issue 3's targets).

    .venv/bin/python benchmarks/bench_synth.py [--presets small medium large] [--keep]

Each preset is generated in a fresh interpreter (layout, ray casting from every station, noise,
outliers, streaming to ``cloud.ply``, the preview), timed, with its peak resident memory (VmHWM).
Then the sequence of the z slices and its ground truth is made and timed. Target: the large
preset (>= 100 M points, >= 300 cylinders) in a few minutes on 2 cores and under 4 GB.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "out"


def vm_hwm() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return 0


def measure(preset: str, out: Path) -> dict:
    from slicetrack.synth.scene import generate_scene
    from slicetrack.synth.sequence_gt import write_sequence_gt

    generate_scene(Path(tempfile.mkdtemp()) / "warm", preset="small", seed=99)   # compile outside the timing
    t = time.perf_counter()
    doc = generate_scene(out / "scene", preset=preset, seed=2026)
    dt = time.perf_counter() - t
    peak_scene = vm_hwm()
    t = time.perf_counter()
    _, gt, tracks = write_sequence_gt(out / "scene", out / "seq-z")
    dt_seq = time.perf_counter() - t
    n = doc["scan"]["points"]
    return {"preset": preset, "points": n, "cylinders": len(doc["cylinders"]),
            "distractors": len(doc["distractors"]), "stations": len(doc["stations"]),
            "seconds": round(dt, 1), "Mpts_per_s": round(n / dt / 1e6, 2), "peak_GB": round(peak_scene / 1e9, 2),
            "sequence_seconds": round(dt_seq, 1), "gt_boxes": len(gt), "tracks": len(tracks),
            "peak_GB_with_sequence": round(vm_hwm() / 1e9, 2)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["small", "medium", "large"])
    ap.add_argument("--keep", action="store_true", help="keep the scenes in benchmarks/out/")
    ap.add_argument("--measure", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(args.measure[0], Path(args.measure[1]))))
        return 0
    OUT.mkdir(exist_ok=True)
    rows = []
    for preset in args.presets:
        out = OUT / f"synth-{preset}"
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        p = subprocess.run([sys.executable, __file__, "--measure", preset, str(out)], capture_output=True, text=True)
        if p.returncode != 0:
            print(p.stderr)
            return 1
        r = json.loads(p.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(json.dumps(r), flush=True)
        if not args.keep:
            shutil.rmtree(out, ignore_errors=True)
    print(f"\n{'preset':>7} {'points':>12} {'cyl':>5} {'scene s':>8} {'M pts/s':>8} {'peak GB':>8} "
          f"{'seq s':>6} {'gt boxes':>9}")
    for r in rows:
        print(f"{r['preset']:>7} {r['points']:>12,} {r['cylinders']:>5} {r['seconds']:>8} {r['Mpts_per_s']:>8} "
              f"{r['peak_GB']:>8} {r['sequence_seconds']:>6} {r['gt_boxes']:>9,}")
    large = [r for r in rows if r["preset"] == "large"]
    if large:
        r = large[0]
        ok = r["points"] >= 100e6 and r["cylinders"] >= 300 and r["seconds"] < 600 and r["peak_GB"] < 4
        print("large preset target (>= 100 M points, >= 300 cylinders, < 10 min, < 4 GB):", "met" if ok else "NOT met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
