"""``slicetrack detect`` on synthetic plants whose seeds training never saw (issue 6).

    .venv/bin/python benchmarks/bench_detect.py accuracy [--seed 12] [--noise 0 1 3 5 10] [--axes z]
    .venv/bin/python benchmarks/bench_detect.py speed [--preset large] [--seed 12] [--noise 1] [--repeat 3]
    .venv/bin/python benchmarks/bench_detect.py density [--preset small] [--density 1 2 3 5]

* **accuracy**: medium plants at each noise level (DESIGN.md's contract: sigma = p % of the radius):
  strict recall over cylinders crossing >= 4 frames (target >= 0.95), recall over all cylinders,
  precision over all detections (target >= 0.97), and beside them, on the same scene, the plain floor
  of DESIGN.md section 5 (our own implementation in ``benchmarks/baselines``; z only and x+y+z);
* **speed**: per-stage and end-to-end time with file reading on one plant (target <= 0.03 s per
  1e5 points), and the peak resident set over the loaded interpreter against the xyz array
  (target: under 2x; "loaded" is after a warm-up detection on the small plant, whose freed heap is
  given back first: the compiled kernels and the model are the interpreter's, not the cloud's;
  ``--cold`` measures from the bare import). The scene's noise moves its lowest point, and with it
  where the slabs fall: medium plant 12's floor (4 M of its 10 M points) lies between two slabs at
  1 % noise and in the first one at 3 % (``--noise 3``), whose frames then hold 8.1 M points, not 3.9 M;
* **density**: time against point density (paper Table 5: nearly flat).

Scenes are made here from their seed when missing (``datasets/generated/bench/``). Figures go to
stdout and ``benchmarks/out/detect-*.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "out"
DATA = ROOT / "datasets" / "generated" / "bench"
sys.path.insert(0, str(Path(__file__).resolve().parent))


def scene(preset: str, seed: int, noise: float, density: float = 1.0) -> Path:
    d = DATA / f"{preset}{seed}-n{noise:g}-d{density:g}"
    if not (d / "scene.json").exists() or not (d / "cloud.ply").exists():
        subprocess.run([sys.executable, "-m", "slicetrack.cli", "synth", "scene", "--preset", preset, "--seed",
                        str(seed), "--noise", str(noise), "--density", str(density), "-o", str(d), "-q"],
                       check=True)
    return d


class PeakRSS:
    """Samples this process's resident set every 20 ms (``/proc/self/status``): the peak, the peak
    while each ``stage`` lasted (set it from a progress callback) and the first sample of each: what
    the stage found resident when it began (the pipeline gives the heap back between stages, so a
    high start is what the stages before left behind, not the stage's own)."""

    def __init__(self) -> None:
        self.peak = self.now()
        self.stage = "start"
        self.stage_peaks: dict[str, int] = {}
        self.stage_starts: dict[str, int] = {}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def now() -> int:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
        return 0

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            now, stage = self.now(), self.stage
            self.peak = max(self.peak, now)
            self.stage_peaks[stage] = max(self.stage_peaks.get(stage, 0), now)
            self.stage_starts.setdefault(stage, now)

    def __enter__(self) -> "PeakRSS":
        self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join()


def trim_heap() -> None:
    """Give freed heap memory back to the system (glibc keeps it otherwise, and a later peak would
    reuse it unseen)."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):     # pragma: no cover - not glibc
        pass


def run_detect(cloud: Path, out: Path, axes: tuple[str, ...], *, model: str | None = None,
               workers: int | None = None, proposal_memory: float | None | str = "default") -> dict:
    from slicetrack.detection.pipeline import DetectParams, detect_cloud

    trim_heap()
    base = PeakRSS.now()
    with PeakRSS() as rss:
        def progress(stage: str, done: int, total: int) -> None:
            rss.stage = stage

        extra = {} if proposal_memory == "default" else {"proposal_memory": proposal_memory}
        run = detect_cloud(cloud, out, model=model, params=DetectParams(axes=axes, workers=workers, **extra),
                           progress=progress)
    return {"cylinders": run.cylinders, "timings": run.timings, "points": run.run["input"]["points"],
            "peak_over_base": rss.peak - base,
            "stage_peaks_over_base": {k: v - base for k, v in rss.stage_peaks.items()},
            "stage_starts_over_base": {k: v - base for k, v in rss.stage_starts.items()}}


def evaluate(det, truth_path: Path, axes) -> dict:
    from slicetrack.datasets.cylinders_file import read_truth_cylinders
    from slicetrack.evaluation.cylinders import evaluate_cylinders
    from slicetrack.geometry.cylinders import Cylinder

    truth = [Cylinder.from_json(r) for r in read_truth_cylinders(truth_path)]
    ev = evaluate_cylinders(det, truth, slicing_axes=axes)
    s, a = ev.strict.total, ev.all.total
    return {"strict_recall": s.recall, "recall_all": a.recall, "precision": a.precision,
            "strict_precision": s.precision, "n_truth": len(truth), "n_strict": s.n_truth,
            "n_detected": len(det),
            "strict_invariant": ev.strict.by_orientation.get("invariant").recall
            if ev.strict.by_orientation.get("invariant") else None,
            "strict_variant": ev.strict.by_orientation.get("variant").recall
            if ev.strict.by_orientation.get("variant") else None}


def floor(cloud: Path, truth: Path, axes) -> dict | None:
    try:
        from baselines.plain_floor import plain_floor
    except ImportError as exc:      # pragma: no cover - the baselines live beside this script
        print(f"  (plain floor unavailable: {exc})")
        return None
    from slicetrack.datasets.clouds import read_cloud

    c = read_cloud(cloud)
    t = time.perf_counter()
    det = plain_floor(c, axes=axes)
    dt = time.perf_counter() - t
    return {**evaluate(det, truth, ("z",) if axes == ("z",) else axes), "seconds": dt}


def fmt(v) -> str:
    return "   -  " if v is None else f"{v:6.3f}"


def accuracy(args) -> None:
    rows = []
    print(f"{'noise %':>8} {'method':<22} {'strict R':>9} {'R all':>7} {'prec':>7} {'s':>8} {'s/1e5':>7}")
    for noise in args.noise:
        d = scene("medium", args.seed, noise)
        res = run_detect(d / "cloud.ply", d / f"detect-{'+'.join(args.axes)}", tuple(args.axes), model=args.model)
        ev = evaluate(res["cylinders"], d / "scene.json", tuple(args.axes))
        tot = res["timings"]["total"]
        row = {"noise": noise, "method": f"slicetrack {'+'.join(args.axes)}", **ev, "seconds": tot,
               "s_per_1e5": tot / res["points"] * 1e5, "timings": res["timings"]}
        rows.append(row)
        print(f"{noise:>8g} {row['method']:<22} {fmt(ev['strict_recall']):>9} {fmt(ev['recall_all']):>7} "
              f"{fmt(ev['precision']):>7} {tot:8.1f} {row['s_per_1e5']:7.3f}", flush=True)
        for axes in (("z",), ("x", "y", "z")):
            f = floor(d / "cloud.ply", d / "scene.json", axes)
            if f is None:
                continue
            f.update(noise=noise, method=f"plain floor {'+'.join(axes)}", s_per_1e5=f["seconds"] / res["points"] * 1e5)
            rows.append(f)
            print(f"{noise:>8g} {f['method']:<22} {fmt(f['strict_recall']):>9} {fmt(f['recall_all']):>7} "
                  f"{fmt(f['precision']):>7} {f['seconds']:8.1f} {f['s_per_1e5']:7.3f}", flush=True)
    write("accuracy", rows)


def speed(args) -> None:
    d = scene(args.preset, args.seed, args.noise)
    cold = PeakRSS.now()
    if args.warm:
        # the loaded interpreter: slicetrack's compiled kernels and the model in memory, from a
        # detection on the small plant (its freed heap given back before the measured run)
        w = scene("small", args.seed, 1.0)
        run_detect(w / "cloud.ply", w / "detect-z", ("z",), model=args.model, workers=args.workers,
                   proposal_memory=args.proposal_memory)
        print(f"  warm-up on the small plant: +{(PeakRSS.now() - cold) / 2**20:,.0f} MiB resident after it")
    if args.repeat < 1:
        raise SystemExit(f"--repeat {args.repeat}: must be at least 1")
    runs = []
    for k in range(args.repeat):
        res = run_detect(d / "cloud.ply", d / "detect-z", ("z",), model=args.model, workers=args.workers,
                         proposal_memory=args.proposal_memory)
        runs.append(res)
        _print_speed(res, args, f" (run {k + 1} of {args.repeat})" if args.repeat > 1 else "")
    n = runs[0]["points"]
    xyz_bytes = n * 3 * 4
    if len(runs) > 1:
        # one run does not show a memory change: the threads' heaps move the peak by half the xyz
        # array from run to run (medium plant 12 at 3 %: 2.01-2.57x with the same code)
        peaks = sorted(r["peak_over_base"] / xyz_bytes for r in runs)
        totals = sorted(r["timings"]["total"] for r in runs)
        print(f"  over {len(runs)} runs: peak {peaks[0]:.2f} / {statistics.median(peaks):.2f} / {peaks[-1]:.2f}x, "
              f"total {totals[0]:.1f} / {statistics.median(totals):.1f} / {totals[-1]:.1f} s (min / median / max)")
    res = runs[-1]
    tot = res["timings"]["total"]
    name = f"speed-{args.preset}" + ("" if args.noise == 1.0 else f"-n{args.noise:g}")
    write(name, {"points": n, "noise": args.noise, "timings": res["timings"], "s_per_1e5": tot / n * 1e5,
                 "peak_over_base": res["peak_over_base"], "stage_peaks_over_base": res["stage_peaks_over_base"],
                 "stage_starts_over_base": res["stage_starts_over_base"],
                 "runs": [{"timings": r["timings"], "peak_over_base": r["peak_over_base"],
                           "stage_peaks_over_base": r["stage_peaks_over_base"],
                           "stage_starts_over_base": r["stage_starts_over_base"]} for r in runs],
                 "warm": args.warm, "workers": args.workers, "proposal_memory": args.proposal_memory,
                 "xyz_bytes": xyz_bytes})


def _print_speed(res: dict, args, label: str) -> None:
    n = res["points"]
    xyz_bytes = n * 3 * 4
    print(f"{args.preset} seed {args.seed} at {args.noise:g} % noise: {n:,} points{label}")
    for k, v in res["timings"].items():
        print(f"  {k:<16} {v:8.2f} s")
    tot = res["timings"]["total"]
    print(f"  end to end {tot / n * 1e5:.4f} s per 1e5 points (target 0.03)")
    print(f"  peak resident set over the {'warm' if args.warm else 'freshly imported'} interpreter "
          f"{res['peak_over_base'] / 2**20:,.0f} MiB = {res['peak_over_base'] / xyz_bytes:.2f} x the xyz array "
          f"(target < 2)")
    # a stage runs from its first progress report to the next stage's: "write" holds the model's
    # loading and the first slices' proposals, "proposals" the rest of them
    print("  peak by stage: " + ", ".join(f"{k} {v / xyz_bytes:.2f}x" for k, v in res["stage_peaks_over_base"].items()))
    print("  resident at each stage's start: "
          + ", ".join(f"{k} {v / xyz_bytes:.2f}x" for k, v in res["stage_starts_over_base"].items()), flush=True)


def density(args) -> None:
    rows = []
    for dens in args.density:
        d = scene(args.preset, args.seed, 1.0, dens)
        res = run_detect(d / "cloud.ply", d / "detect-z", ("z",), model=args.model)
        rows.append({"density": dens, "points": res["points"], "timings": res["timings"]})
        print(f"density {dens:g}x: {res['points']:,} points, {res['timings']['total']:.1f} s "
              f"(proposals {res['timings'].get('proposals z', 0):.1f} s)", flush=True)
    base = rows[0]["timings"]["total"]
    for r in rows:
        print(f"  {r['density']:g}x  time ratio {r['timings']['total'] / base:.2f}  points ratio "
              f"{r['points'] / rows[0]['points']:.2f}")
    write(f"density-{args.preset}", rows)


def write(name: str, doc) -> None:
    OUT.mkdir(exist_ok=True)
    (OUT / f"detect-{name}.json").write_text(json.dumps(doc, indent=1, default=str))


def _budget(v: str):
    return v if v == "default" else None if v == "none" else float(v)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("accuracy")
    p.add_argument("--seed", type=int, default=12)
    p.add_argument("--noise", type=float, nargs="+", default=[0, 1, 3, 5, 10])
    p.add_argument("--axes", nargs="+", default=["z"])
    p = sub.add_parser("speed")
    p.add_argument("--preset", default="large")
    p.add_argument("--seed", type=int, default=12)
    p.add_argument("--noise", type=float, default=1.0, help="noise of the scene, %% of the radius (default 1)")
    p.add_argument("--workers", type=int, default=None, help="proposal threads (default: up to 2)")
    p.add_argument("--proposal-memory", type=_budget, default="default",
                   help="the proposals' memory budget, times the xyz array ('none': no limit; default: "
                        "DetectParams')")
    p.add_argument("--repeat", type=int, default=1,
                   help="measured detections, one after another (min / median / max of their peaks and times)")
    p.add_argument("--cold", dest="warm", action="store_false",
                   help="measure memory over the freshly imported interpreter, without a warm-up run")
    p = sub.add_parser("density")
    p.add_argument("--preset", default="small")
    p.add_argument("--seed", type=int, default=12)
    p.add_argument("--density", type=float, nargs="+", default=[1, 2, 3, 5])
    for q in sub.choices.values():
        q.add_argument("--model", default=None, help="model folder (default: the shipped one)")
    args = ap.parse_args()
    {"accuracy": accuracy, "speed": speed, "density": density}[args.what](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
