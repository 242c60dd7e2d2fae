"""Slicing speed and memory against a plain per-frame boolean-mask slicer (issue 2's targets).

    .venv/bin/python benchmarks/bench_slicing.py [--sizes 1e6 1e7 5e7] [--keep]

A fixed 20 x 15 x 8 m scene of surfaces (floor, walls, platforms, pipes in three directions, tanks,
boxes; 80 frames at the defaults) is sampled at each size into ``benchmarks/out/``. Each size is then
measured in a fresh interpreter, so its peak resident memory is its own:

* slicing only (bounds, count, fill; no file reading, no image encoding), points per second, best
  of three, after one warm-up on a small cloud (numba compilation is not slicing);
* peak RSS growth over the loaded interpreter, against the xyz array (target: under 2x for 10 M
  points and more);
* the per-frame mask slicer of the contract run in the same process on the same points, and the
  ratio (target: >= 10x);
* PNG writing of all frames, separately: OpenCV's default level 3 on one thread against ours
  (level 1, two threads).

Targets: >= 30 M points/s on this 2-core machine and >= 10x the mask baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "out"


# ---------------------------------------------------------------------- the scene
def make_scene(n: int, path: Path, seed: int = 0) -> None:
    """Sample about ``n`` points on the fixed 20 x 15 x 8 m scene; write (n, 3) float32 .npy."""
    from slicetrack.geometry.sampling import box_surface, cylinder_surface, rectangle

    rng = np.random.default_rng(seed)
    layout = np.random.default_rng(1234)  # the scene's geometry never changes with n
    pipes = []
    for _ in range(40):
        kind = layout.integers(3)
        r = float(layout.choice([0.03, 0.05, 0.08, 0.15, 0.3]))
        if kind == 0:
            x, y = layout.uniform([1, 1], [19, 14])
            pipes.append(((x, y, 0.0), (x, y, 8.0), r))
        elif kind == 1:
            y, z = layout.uniform([1, 0.5], [14, 7.5])
            pipes.append(((0.5, y, z), (19.5, y, z), r))
        else:
            x, z = layout.uniform([1, 0.5], [19, 7.5])
            pipes.append(((x, 0.5, z), (x, 14.5, z), r))
    tanks = [((4, 4, 0), (4, 4, 6), 1.5), ((15, 10, 0), (15, 10, 7), 2.0)]
    rects = [((0, 0, 0), (20, 0, 0), (0, 15, 0)),      # floor
             ((0, 15, 0), (20, 0, 0), (0, 0, 8)),      # back wall
             ((0, 0, 0), (0, 15, 0), (0, 0, 8)),       # side wall
             ((8, 2, 3), (8, 0, 0), (0, 6, 0)),        # platforms
             ((2, 8, 5), (6, 0, 0), (0, 5, 0))]
    boxes = [((10, 1, 0), (12, 3, 1.5)), ((6, 11, 0), (7, 13, 2.5))]
    area = (sum(2 * np.pi * r * np.linalg.norm(np.subtract(p1, p0)) for p0, p1, r in pipes + tanks)
            + sum(np.linalg.norm(np.cross(a, b)) for _, a, b in rects)
            + sum(2 * (np.prod(np.subtract(hi, lo)[[0, 1]]) + np.prod(np.subtract(hi, lo)[[0, 2]])
                       + np.prod(np.subtract(hi, lo)[[1, 2]])) for lo, hi in boxes))
    density = n / area
    parts = [cylinder_surface(p0, p1, r, density, rng).astype(np.float32) for p0, p1, r in pipes + tanks]
    parts += [rectangle(c, a, b, density, rng).astype(np.float32) for c, a, b in rects]
    parts += [box_surface(lo, hi, density, rng).astype(np.float32) for lo, hi in boxes]
    xyz = np.concatenate(parts)
    xyz += rng.normal(scale=0.003, size=xyz.shape).astype(np.float32)
    np.save(path, xyz)


# ---------------------------------------------------------------------- the baseline
def mask_slicer(xyz: np.ndarray, interval=0.1, half_width=0.035, pixel=0.01):
    """The plain reading of the contract: one boolean mask over all points per frame."""
    c = xyz[:, 2].astype(np.float64)
    a = xyz[:, 0].astype(np.float64)
    b = xyz[:, 1].astype(np.float64)
    c_min, a_min, b_max = c.min(), a.min(), b.max()
    L = int(np.floor((c.max() - c_min) / interval))
    out = []
    for i in range(1, L + 1):
        m = np.abs(c - (c_min + i * interval)) <= half_width
        idx = np.nonzero(m)[0]
        col = np.floor((a[idx] - a_min) / pixel).astype(np.int64)
        row = np.floor((b_max - b[idx]) / pixel).astype(np.int64)
        out.append((idx, col, row))
    return out


def rss_now() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def peak_rss() -> int:
    """VmHWM: this process's resident high-water mark (unlike ru_maxrss it does not survive exec)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def reset_peak() -> None:
    """Reset VmHWM to the current RSS (Linux >= 4.0), so the peak measured is the slicer's own."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


# ---------------------------------------------------------------------- one size, in its own process
def measure(path: Path) -> dict:
    from slicetrack.datasets.pointcloud import PointCloud
    from slicetrack.slicing import slice_cloud
    from slicetrack.slicing.output import write_sequence

    slice_cloud(np.random.default_rng(0).uniform(0, 1, (200_000, 3)))  # compile outside the timing
    reset_peak()
    base = rss_now()
    xyz = np.load(path)
    cloud = PointCloud(xyz)  # float32 xyz, origin 0: no copy
    xyz_bytes = xyz.nbytes
    times = []
    result = None
    for _ in range(3):
        result = None
        t = time.perf_counter()
        result = slice_cloud(cloud)
        times.append(time.perf_counter() - t)
    peak = peak_rss()
    n = len(xyz)

    t = time.perf_counter()
    ref = mask_slicer(xyz)
    t_mask = time.perf_counter() - t
    assert len(ref) == result.frames
    assert all(len(r[0]) == k for r, k in zip(ref, result.counts)), "the baseline disagrees"
    del ref

    png = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, level, workers in (("opencv default (level 3, 1 thread)", 3, 1),
                                      ("ours (level 1, 2 threads)", 1, 2)):
            target = Path(tmp) / f"seq{level}{workers}"
            t = time.perf_counter()
            write_sequence(result, target, png_compression=level, workers=workers)
            dt = time.perf_counter() - t
            size = sum(p.stat().st_size for p in (target / "img1").iterdir())
            png[label] = {"seconds": round(dt, 3), "frames_per_s": round(result.frames / dt, 1),
                          "MB": round(size / 1e6, 1)}
    return {"requested": int(path.stem.split("_")[-1]), "points": n, "frames": result.frames, "image": [result.mapping.width, result.mapping.height],
            "slice_s": round(min(times), 4), "Mpts_per_s": round(n / min(times) / 1e6, 1),
            "mask_s": round(t_mask, 3), "speedup_vs_mask": round(t_mask / min(times), 1),
            "xyz_MB": round(xyz_bytes / 1e6, 1), "peak_growth_MB": round((peak - base) / 1e6, 1),
            "peak_growth_over_xyz": round((peak - base) / xyz_bytes, 2), "png": png}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", nargs="+", type=float, default=[1e6, 1e7, 5e7])
    ap.add_argument("--keep", action="store_true", help="keep the sampled scenes in benchmarks/out/")
    ap.add_argument("--measure", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(Path(args.measure))))
        return 0
    OUT.mkdir(exist_ok=True)
    import numba

    print(f"slicing benchmark, {os.cpu_count()} cores, numba threads {numba.get_num_threads()}")
    rows = []
    for size in args.sizes:
        n = int(size)
        path = OUT / f"scene_{n}.npy"
        if not path.exists():
            print(f"sampling the scene at {n:,} points ...", flush=True)
            make_scene(n, path)
        p = subprocess.run([sys.executable, __file__, "--measure", str(path)], capture_output=True, text=True)
        if p.returncode != 0:
            print(p.stderr)
            return 1
        r = json.loads(p.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(json.dumps(r, indent=1), flush=True)
        if not args.keep:
            path.unlink()
    print()
    print(f"{'points':>12} {'frames':>6} {'slice s':>8} {'Mpts/s':>7} {'mask s':>7} {'x mask':>7} "
          f"{'peak/xyz':>8} {'png ours fps':>12} {'png cv2 fps':>11}")
    for r in rows:
        png = list(r["png"].values())
        print(f"{r['points']:>12,} {r['frames']:>6} {r['slice_s']:>8} {r['Mpts_per_s']:>7} {r['mask_s']:>7} "
              f"{r['speedup_vs_mask']:>7} {r['peak_growth_over_xyz']:>8} {png[1]['frames_per_s']:>12} "
              f"{png[0]['frames_per_s']:>11}")
    ok = all(r["Mpts_per_s"] >= 30 and r["speedup_vs_mask"] >= 10 for r in rows) and all(
        r["peak_growth_over_xyz"] < 2 for r in rows if r["requested"] >= 10_000_000)
    print("targets (>= 30 M pts/s, >= 10x mask, peak growth < 2x xyz from 10 M):", "met" if ok else "NOT met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
