"""Replay the tracking and 3D recovery of saved detections, with changed recovery parameters (issue 6).

    .venv/bin/python benchmarks/bench_recovery.py DETECTION... [--set NAME=VALUE ...] [--workers 2]
    .venv/bin/python benchmarks/bench_recovery.py --scenes 12-3 777-10 26-3 [--set ...]

A DETECTION is a folder ``slicetrack detect`` (or ``bench_detect.py accuracy``) wrote for a synthetic
scene: its ``seq-<axis>/`` folders hold the images, ``points.npz`` and the proposals
(``det/proposals.csv``), and the scene's ``scene.json`` and ``cloud.ply`` sit beside it (``--truth``
and ``--cloud`` name them otherwise). ``--scenes SEED-NOISE`` names the benchmark's own detections
(``datasets/generated/bench/medium<SEED>-n<NOISE>-d1/detect-z``).

Per detection the saved proposals are tracked again with the detection's model (the tracker is
deterministic, so its tracks are the detection's own), every track is recovered with the detection's
recovery parameters changed by ``--set`` (``RecoveryParams`` field names; ``fit.NAME`` for the fit's
``CylinderFitParams``; fields the detection's ``run.json`` lacks, added since it was made, take
their current defaults, and the fields it holds keep its values: each whose default has changed
since is listed under the scene, to be ``--set`` for the change to be measured), the fits are
fused and checked as ``detect`` does, and the cylinders are scored against the truth: strict
recall, recall over all and precision, beside the detection's own ``cylinders.json`` scored the
same way. Without ``--set``, and with the code the detection was made with, the replay gives the
detection's cylinders exactly (the ``same`` column says whether it does; tests/test_detect_cli.py
checks it): that is what makes a replayed change's figures stand for a detection run with it, at
a fraction of the time (the proposals are three quarters of a detection).

``--diff`` lists, per scene, the truth cylinders found or lost and the false detections added or
gone against the detection. ``--why`` says what each replayed false detection lies on (the
semantic classes of its points in the synthetic cloud) and, for each strict miss, its points and
the reasons the fits that would have matched it were refused. Figures go to stdout and
``benchmarks/out/recovery.json``.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import fields
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "out"
BENCH = ROOT / "datasets" / "generated" / "bench"


def parse_sets(items: list[str]) -> dict[str, object]:
    """``NAME=VALUE`` pairs, values as Python literals (``True``, ``0.3``, ``(0.1, 0.2)``) or else as
    the word itself (``fit.loss=linear``)."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise SystemExit(f"--set {item!r}: expected NAME=VALUE")
        if value.strip().lower() in ("true", "false"):
            out[name.strip()] = value.strip().lower() == "true"
            continue
        try:
            out[name.strip()] = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            out[name.strip()] = value.strip()
    return out


def recovery_params(base: dict, sets: dict[str, object]):
    """The detection's ``RecoveryParams`` (its ``run.json`` values) with ``sets`` applied."""
    from slicetrack.detection.recovery import RecoveryParams
    from slicetrack.geometry.cylinder_fit import CylinderFitParams as FitParams

    names = {f.name for f in fields(RecoveryParams)}
    fit_names = {f.name for f in fields(FitParams)}
    fit = {k: _tuple(v) for k, v in base.get("fit", {}).items() if k in fit_names}
    top = {k: _tuple(v) for k, v in base.items() if k in names and k != "fit"}
    for name, value in sets.items():
        if name.startswith("fit."):
            if name[4:] not in fit_names:
                raise SystemExit(f"--set {name}: CylinderFitParams has no field {name[4:]!r}")
            fit[name[4:]] = value
        elif name in names:
            top[name] = value
        else:
            raise SystemExit(f"--set {name}: RecoveryParams has no field {name!r}")
    return RecoveryParams(**top, fit=FitParams(**fit))


def stale_fields(base: dict, sets: dict[str, object]) -> list[str]:
    """The fields whose value in the detection's ``run.json`` differs from today's default and that
    ``sets`` leaves alone, as ``name=value (today default)``: the replay keeps the detection's value,
    so a change of that default is not measured unless it is ``--set``."""
    from dataclasses import asdict

    from slicetrack.detection.recovery import RecoveryParams

    today = asdict(RecoveryParams())
    pairs = [(k, v, today.get(k)) for k, v in base.items() if k != "fit" and k in today]
    pairs += [(f"fit.{k}", v, today["fit"].get(k)) for k, v in base.get("fit", {}).items() if k in today["fit"]]
    return [f"{k}={v!r} (today {now!r})" for k, v, now in pairs if k not in sets and _tuple(v) != _tuple(now)]


def _tuple(v):
    return tuple(v) if isinstance(v, list) else v


def replay(detection: str, truth: str, cloud: str, sets: dict[str, object], *, why: bool = False) -> dict:
    """One detection replayed (see the module docstring): its figures and cylinders, both ways, and
    with ``why`` what its false detections lie on and why its strict misses' fits were refused."""
    from slicetrack.datasets.clouds import open_cloud
    from slicetrack.datasets.sequence import SequenceFolder
    from slicetrack.detection.mdp import MDPTracker
    from slicetrack.detection.pipeline import axis_name
    from slicetrack.detection.recovery import fuse_and_check, recover_sequence
    from slicetrack.detection.tracker_files import load_tracker
    from slicetrack.slicing.mapping import SliceMapping

    det = Path(detection)
    run = json.loads((det / "run.json").read_text(encoding="utf-8"))
    rp = recovery_params(run["parameters"]["recovery"], sets)
    tracker, _ = load_tracker(run["model"]["path"])
    loaded = open_cloud(cloud).read_xyz()
    t0 = time.perf_counter()
    recovered, failures = [], []
    for axis in run["parameters"]["axes"]:
        folder = SequenceFolder(det / f"seq-{axis_name(axis)}")
        props = folder.read_proposals()
        res = MDPTracker(tracker).track(folder.read_image, folder.frames, props)
        mapping = SliceMapping.from_json(folder.slices_json(), where=str(folder.path / "slices.json"))
        offsets, indices = folder.point_index()
        good, bad = recover_sequence(res.tracks, loaded.xyz, mapping, offsets, indices, params=rp,
                                     sequence=axis_name(axis))
        recovered += good
        failures += bad
    cylinders, labels, _, refused = fuse_and_check(recovered, failures, loaded.xyz, loaded.origin, rp)
    seconds = time.perf_counter() - t0
    axes = tuple(run["parameters"]["axes"])
    saved = _saved_cylinders(det / "cylinders.json")
    row = {"detection": str(det), "seconds": round(seconds, 1), "sets": {k: repr(v) for k, v in sets.items()},
           "replayed": score(cylinders, truth, axes), "saved": score(saved, truth, axes),
           "same": _same(cylinders, saved), "stale": stale_fields(run["parameters"]["recovery"], sets)}
    if why:
        row["why"] = explain(cylinders, labels, refused, truth, cloud, axes, origin=loaded.origin)
    return row


def explain(cylinders: list, labels: np.ndarray, refused: list, truth: str, cloud: str, axes: tuple, *,
            origin: np.ndarray) -> dict:
    """What the false detections lie on and why the strict misses were not found.

    Returns ``{"false": [...], "missed": [...]}``: per false detection its place (:func:`_key`),
    its labelled points and their count per semantic class of the synthetic cloud (most first) and
    per instance (the truth cylinder it is a piece of, when one holds most of them); per strict
    miss its id, radius, its points in the cloud and the reasons of the refused fits that satisfy
    the matching rule against it.
    """
    from slicetrack.datasets.clouds import read_cloud
    from slicetrack.datasets.cylinders_file import read_truth_cylinders
    from slicetrack.evaluation.cylinders import evaluate_cylinders
    from slicetrack.geometry.cylinders import Cylinder, admissible_matrix

    meta = json.loads(Path(truth).read_text(encoding="utf-8"))
    names = meta.get("semantic_names", {})
    ref = [Cylinder.from_json(r) for r in read_truth_cylinders(truth)]
    ev = evaluate_cylinders(cylinders, ref, slicing_axes=axes)
    fields_ = read_cloud(cloud).fields
    semantic, instance = np.asarray(fields_["semantic"]), np.asarray(fields_["instance"])
    by_id = {c.id: c for c in cylinders}
    labels = np.asarray(labels)

    def counted(values: np.ndarray) -> list[tuple[int, int]]:
        v, n = np.unique(values, return_counts=True)
        return [(int(a), int(b)) for a, b in sorted(zip(v, n), key=lambda x: -x[1])]

    def name(k: int) -> str:
        return str(names.get(str(k), k)) if isinstance(names, dict) else str(names[k])

    false = []
    for fid in ev.false_ids:
        on = labels == fid
        false.append({"where": _key(by_id[fid]), "points": int(on.sum()),
                      "classes": [(name(k), n) for k, n in counted(semantic[on])],
                      "instances": counted(instance[on])[:3]})
    fits = [(r.reason, r.fit) for r in refused if r.fit is not None and np.all(np.isfinite(r.fit.p0))
            and np.all(np.isfinite(r.fit.p1)) and r.fit.length > 0 and np.isfinite(r.fit.radius)]
    strict = [c for c in ref if c.id in set(ev.missed_strict)]
    hits = (admissible_matrix([Cylinder(id=i + 1, p0=f.p0 + origin, p1=f.p1 + origin, radius=f.radius)
                               for i, (_, f) in enumerate(fits)], strict)
            if fits and strict else np.zeros((len(fits), len(strict)), bool))
    points = np.bincount(instance[instance > 0].astype(np.int64)) if np.any(instance > 0) else np.zeros(1, int)
    missed = [{"id": c.id, "radius": c.radius, "points": int(points[c.id]) if c.id < len(points) else 0,
               "refused": [fits[i][0] for i in np.flatnonzero(hits[:, j])]} for j, c in enumerate(strict)]
    return {"false": false, "missed": missed}


def _saved_cylinders(path: Path) -> list:
    from slicetrack.datasets.cylinders_file import read_cylinders_json
    from slicetrack.geometry.cylinders import Cylinder

    return [Cylinder.from_json(r) for r in read_cylinders_json(path)[0]]


def _same(a: list, b: list) -> bool:
    """Whether two cylinder lists agree, in order, within 1e-9 m (ends and radius)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if not (np.allclose(x.p0, y.p0, atol=1e-9, rtol=0) and np.allclose(x.p1, y.p1, atol=1e-9, rtol=0)
                and abs(x.radius - y.radius) <= 1e-9):
            return False
    return True


def score(cylinders: list, truth: str, axes: tuple) -> dict:
    """Strict recall, recall over all, precision, and which truth cylinders and detections match."""
    from slicetrack.datasets.cylinders_file import read_truth_cylinders
    from slicetrack.evaluation.cylinders import evaluate_cylinders
    from slicetrack.geometry.cylinders import Cylinder

    ref = [Cylinder.from_json(r) for r in read_truth_cylinders(truth)]
    ev = evaluate_cylinders(cylinders, ref, slicing_axes=axes)
    by_id = {c.id: c for c in cylinders}
    s, a = ev.strict.total, ev.all.total
    return {"strict_recall": s.recall, "recall_all": a.recall, "precision": a.precision,
            "n_detected": len(cylinders), "missed_strict": sorted(ev.missed_strict),
            "found": sorted(t for _, t in ev.matches), "false": [_key(by_id[i]) for i in ev.false_ids]}


def _key(c) -> str:
    """A detection named by where it is (ids change between runs): its midpoint and radius."""
    m = (np.asarray(c.p0) + np.asarray(c.p1)) / 2
    return f"({m[0]:.2f}, {m[1]:.2f}, {m[2]:.2f}) r {c.radius:.3f}"


def resolve(args) -> list[tuple[str, str, str]]:
    jobs = []
    for d in args.detections:
        d = Path(d)
        scene = d.parent
        jobs.append((str(d), args.truth or str(scene / "scene.json"), args.cloud or str(scene / "cloud.ply")))
    for s in args.scenes:
        seed, _, noise = s.partition("-")
        d = BENCH / f"medium{seed}-n{noise}-d1"
        jobs.append((str(d / "detect-z"), str(d / "scene.json"), str(d / "cloud.ply")))
    for det, truth, cloud in jobs:
        for p in (Path(det) / "run.json", Path(truth), Path(cloud)):
            if not p.exists():
                raise SystemExit(f"{p}: no such file (run bench_detect.py accuracy for that scene first)")
    if not jobs:
        raise SystemExit("name at least one detection folder or --scenes SEED-NOISE")
    return jobs


def fmt(f: dict) -> str:
    return f"{f['strict_recall']:.3f} / {f['recall_all']:.3f} / {f['precision']:.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("detections", nargs="*", help="detection output folders")
    ap.add_argument("--scenes", nargs="*", default=[], help="SEED-NOISE of the accuracy benchmark's scenes")
    ap.add_argument("--set", dest="sets", nargs="*", default=[], metavar="NAME=VALUE",
                    help="RecoveryParams fields to change (fit.NAME for CylinderFitParams)")
    ap.add_argument("--truth", default=None, help="scene.json (default: beside the detection folder)")
    ap.add_argument("--cloud", default=None, help="the cloud (default: cloud.ply beside the detection folder)")
    ap.add_argument("--workers", type=int, default=2, help="detections replayed at once (processes)")
    ap.add_argument("--diff", action="store_true", help="list what changed against the saved detection")
    ap.add_argument("--why", action="store_true",
                    help="what the false detections lie on, and why the strict misses' fits were refused")
    args = ap.parse_args()
    sets = parse_sets(args.sets)
    recovery_params({}, sets)                       # a misspelt name fails before any work
    jobs = resolve(args)
    print(f"{'detection':<44} {'saved':>21} {'replayed':>21} {'same':>5} {'s':>6}")
    rows = []
    with ProcessPoolExecutor(max(1, args.workers)) as ex:
        futures = [ex.submit(replay, d, t, c, sets, why=args.why) for d, t, c in jobs]
        for fut in futures:
            row = fut.result()
            rows.append(row)
            d = Path(row["detection"])
            name = f"{d.parent.name}/{d.name}"
            print(f"{name[-44:]:<44} {fmt(row['saved']):>21} {fmt(row['replayed']):>21} "
                  f"{'yes' if row['same'] else 'no':>5} {row['seconds']:6.1f}", flush=True)
            if row["stale"]:
                print(f"    kept from the detection, not today's defaults: {', '.join(row['stale'])}")
            if args.diff:
                a, b = row["saved"], row["replayed"]
                for label, xs in (("found", sorted(set(b["found"]) - set(a["found"]))),
                                  ("lost", sorted(set(a["found"]) - set(b["found"]))),
                                  ("false added", sorted(set(b["false"]) - set(a["false"]))),
                                  ("false gone", sorted(set(a["false"]) - set(b["false"])))):
                    if xs:
                        print(f"    {label}: {', '.join(map(str, xs))}")
            if args.why:
                for f in row["why"]["false"]:
                    classes = ", ".join(f"{k} {n}" for k, n in f["classes"])
                    print(f"    false {f['where']}: {f['points']} points ({classes}); instances "
                          f"{', '.join(f'{k}: {n}' for k, n in f['instances'])}")
                for m in row["why"]["missed"]:
                    refused = "; ".join(m["refused"]) or "no refused fit matches it"
                    print(f"    missed {m['id']} (r {m['radius']:.3f} m, {m['points']} points): {refused}")
    totals = {k: sum(len(r[k]["false"]) for r in rows) for k in ("saved", "replayed")}
    print(f"false detections over the {len(rows)} detections: saved {totals['saved']}, "
          f"replayed {totals['replayed']}")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "recovery.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
