"""Reproduce the model shipped in ``src/slicetrack/models/default`` from seeds (``make model``).

The detector first, then the tracker (its SVMs and thresholds) on the detector's proposals of the
detector's sequences and of every slice of the first four verifier plants.

Synthetic data only: medium plants of seeds 11 and 13 sliced along z, and 6,000 rotated-cut
patches of seed 5, for every stage; every third slice of the medium plants of seeds 14 to 25 for the
verifier too (``--verifier-sequences``), and every slice of all of them but the held-back ones for
the strip stage; the trainer's own seed is 0. (Adding every third x slice of the same plants, with
the verifier's profiles, lowered the unseen plants' variant recall from 0.23-0.32 to 0.03-0.06: see
the README. Scanning the verifier's plants at 1, 3, 5 and 10 % noise in turn instead of 1 % found
more pipes at 10 % noise, strict recall on plant 12 0.820 to 0.885, but gave more false detections
at 3 %: precision 0.973 to 0.929 on plant 12 and 0.985 to 0.872 on unseen plant 777.) Data goes to
``datasets/generated/`` (kept between runs: every step is skipped when its output exists, and each
is byte-identical for its seed). Seed 12 and 777 are never used here: the benchmark
(``benchmarks/bench_proposals.py``) tests on them.

    python scripts/train_default_model.py [--data DIR] [--out MODEL] [--tracker-only | --strips-only]

``--strips-only`` keeps the model's cascade, fits its strip stage on the same sequences (the
result is the model trained whole: the strips are the detector's last step) and then the tracker.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRAIN_SEEDS = (11, 13)
VERIFIER_SEEDS = tuple(range(14, 26))
VERIFIER_STEP = 3
#: plants whose whole sequences the tracker also learns from: the Positive SVM reads box sizes, and
#: trained on two plants it learnt that tall boxes are false (so a column's ring never started a track)
TRACKER_EXTRA = 4
PATCH_SEED = 5


def run(*argv: str) -> None:
    print("+ slicetrack", " ".join(argv), flush=True)
    subprocess.run([sys.executable, "-m", "slicetrack.cli", *argv], check=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT / "datasets" / "generated"))
    ap.add_argument("--out", default=None, help="model folder (default: the shipped model's, or with "
                    "--faithful datasets/generated/faithful-model)")
    ap.add_argument("--faithful", action="store_true", help="train the faithful cascade (7.1 windows, no verifier) "
                    "on the same data, for the benchmark's side-by-side comparison")
    ap.add_argument("--tracker-only", action="store_true",
                    help="keep the model's detector and train the tracker only (about 10 minutes)")
    ap.add_argument("--strips-only", action="store_true",
                    help="keep the model's cascade, fit its strip stage and then the tracker (about 30 minutes)")
    args = ap.parse_args()
    if args.strips_only and (args.tracker_only or args.faithful):
        ap.error("--strips-only fits the strip stage and the tracker: not with --tracker-only or --faithful")
    data = Path(args.data)
    if args.out is None:
        args.out = str(data / "faithful-model") if args.faithful else str(ROOT / "src" / "slicetrack" / "models" / "default")
    t0 = time.perf_counter()
    seqs, ver = [], []
    for seed in TRAIN_SEEDS + VERIFIER_SEEDS:
        d = data / f"med{seed}"
        if not (d / "seq-z" / "gt" / "gt.txt").exists():
            run("synth", "scene", "--preset", "medium", "--seed", str(seed), "-o", str(d / "scene"), "-q")
            run("synth", "sequence", str(d / "scene"), "-o", str(d / "seq-z"), "-q")
            (d / "scene" / "cloud.ply").unlink()          # 10 M points: the sequence is all training needs
        if seed in TRAIN_SEEDS:
            seqs.append(str(d / "seq-z"))
        else:
            ver.append(f"{d / 'seq-z'}:{VERIFIER_STEP}")
    patches = data / "patches"
    if not (patches / "index.csv").exists():
        run("synth", "patches", "--cylinders", "150", "--per-cylinder", "20", "--seed", str(PATCH_SEED),
            "-o", str(patches), "-q")
    if args.strips_only:
        run("train", "detector", "--strips-only", "--sequences", *seqs, "--verifier-sequences", *ver,
            "--seed", "0", "-o", args.out)
    elif not args.tracker_only:
        run("train", "detector", "--patches", str(patches), "--sequences", *seqs, "--seed", "0", "-o", args.out,
            *(["--faithful"] if args.faithful else ["--verifier-sequences", *ver]))
    if not args.faithful:
        extra = [v.rpartition(":")[0] for v in ver[:TRACKER_EXTRA]]
        run("train", "tracker", "--detector", args.out, "--sequences", *seqs, *extra, "--seed", "0", "-o", args.out)
    print(f"default model reproduced in {time.perf_counter() - t0:.0f} s: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
