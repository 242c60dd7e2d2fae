"""The ``slicetrack`` command.

Subcommands import their modules lazily, so ``slicetrack info`` or ``slicetrack slice`` never load
Qt. Every failure on bad input is one line naming the file and the problem, with exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from slicetrack import __version__
from slicetrack.errors import SlicetrackError

__all__ = ["main", "build_parser"]

# slicing's own stages come from slicetrack.slicing.files.STAGE_NAMES (imported lazily, with numba)
_STAGE_NAMES = {"scan": "scanning", "truth": "ground truth", "cylinders": "cylinders", "negatives": "negatives"}
_STAGE_UNITS = {"read": "file", "write": "frame", "scan": "ray", "truth": "step", "cylinders": "cyl",
                "negatives": "patch"}


class _Progress:
    """A ``progress(stage, done, total)`` callback drawing one tqdm bar per stage."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self._stage: str | None = None
        self._bar = None

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        from slicetrack.slicing.files import STAGE_NAMES

        if stage != self._stage:
            self.close()
            unit = _STAGE_UNITS.get(stage, "pt")
            name = STAGE_NAMES.get(stage, _STAGE_NAMES.get(stage, stage))
            self._bar = tqdm(total=total, desc=f"{name:>14}", unit=unit,
                             unit_scale=unit in ("pt", "ray"), leave=False, dynamic_ncols=True, file=sys.stderr,
                             disable=None)  # None: no bar when stderr is not a terminal
            self._stage = stage
        if self._bar.total != total:
            self._bar.total = total
        self._bar.update(done - self._bar.n)  # tqdm rate-limits the redraws

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
            self._stage = None


# ---------------------------------------------------------------------- commands
def _slice_params(args: argparse.Namespace):
    from slicetrack.slicing.params import RenderSpec, SliceParams

    return SliceParams(axis=args.axis, interval=args.interval, half_width=args.half_width, pixel=args.pixel,
                       render=RenderSpec(mode=args.render))


def _cmd_info(args: argparse.Namespace) -> int:
    from slicetrack.datasets.clouds import open_cloud

    reader = open_cloud(args.cloud)
    cloud = reader.read()
    print(f"format    {reader.format}" + (f" ({reader.count:,} points stored)" if reader.count is not None else ""))
    print(cloud.describe())
    return 0


def _cmd_slice(args: argparse.Namespace) -> int:
    from slicetrack.slicing.files import slice_file

    params = _slice_params(args)
    progress = _Progress(not args.quiet)
    t0 = time.perf_counter()
    try:
        out, result = slice_file(args.cloud, args.output, params=params, chunk_points=args.chunk_points,
                                 name=args.name, progress=progress)
    finally:
        progress.close()
    m = result.mapping
    counts = result.counts
    print(f"{out}: {m.frames} frames of {m.width} x {m.height} px ({m.pixel:g} m), "
          f"{int(counts.sum()):,} of {m.source.get('points', 0):,} points in frames, "
          f"{time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from slicetrack.datasets.ply import write_ply
    from slicetrack.slicing.contact_sheet import contact_sheet
    from slicetrack.slicing.files import slice_file
    from slicetrack.synth.demo import demo_cloud, demo_truth

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    cloud_path = out / "cloud.ply"
    cloud = demo_cloud(seed=args.seed)
    write_ply(cloud_path, cloud)
    progress = _Progress(not args.quiet)
    try:
        seq, result = slice_file(cloud_path, out / "seq-z", params=_slice_params(args), progress=progress)
    finally:
        progress.close()
    occupied = np.nonzero(result.counts)[0] + 1
    picks = occupied[np.linspace(0, len(occupied) - 1, min(8, len(occupied))).round().astype(int)]
    m = result.mapping
    sheet = contact_sheet([result.render(int(i)) for i in picks],
                          [f"frame {i}  c = {float(m.frame_c(int(i))):.2f} m" for i in picks], columns=4)
    sheet_path = out / "contact_sheet.png"
    cv2.imwrite(str(sheet_path), sheet)
    print(f"demo cloud     {cloud_path}  ({len(cloud):,} points)")
    print(f"slice sequence {seq}  ({m.frames} frames of {m.width} x {m.height} px)")
    print(f"contact sheet  {sheet_path}")
    if args.slice_only:
        return 0
    from slicetrack.datasets.cylinders_file import write_cylinders_json
    from slicetrack.detection.pipeline import DetectParams, detect_cloud
    from slicetrack.evaluation.cylinders import evaluate_cylinders, format_report

    truth = demo_truth()
    write_cylinders_json(out / "truth.json", truth, meta={"units": "m", "source": "slicetrack demo"})
    params = DetectParams(axes=tuple(a for a in args.axes.split("+") if a), slicing=_slice_params(args))
    progress = _Progress(not args.quiet)
    try:
        run = detect_cloud(cloud_path, out, params=params, progress=progress)
    finally:
        progress.close()
    print(f"detection      {out / 'cylinders.json'}  ({len(run.cylinders)} cylinders in "
          f"{run.timings['total']:.1f} s; report {out / 'report.png'})")
    ev = evaluate_cylinders(run.cylinders, truth, slicing_axes=params.axes, interval=params.slicing.interval)
    print(format_report(ev))
    return 0


def _cmd_synth_patches(args: argparse.Namespace) -> int:
    from slicetrack.slicing.params import RenderSpec
    from slicetrack.synth.patches import PatchParams, generate_patches

    params = PatchParams(angle_step=args.angle_step, plane_step=args.plane_step, axis_step=args.axis_step,
                         pixel=args.pixel, half_width=args.half_width, render=RenderSpec(mode=args.render))
    progress = _Progress(not args.quiet)
    try:
        meta = generate_patches(args.output, cylinders=args.cylinders, per_cylinder=args.per_cylinder,
                                negatives=args.negatives, params=params, seed=args.seed, progress=progress)
    finally:
        progress.close()
    by_label: dict[str, int] = {}
    for key, n in meta["counts"].items():
        by_label[key.split("/")[0]] = by_label.get(key.split("/")[0], 0) + n
    print(f"{args.output}: {meta['patches']:,} patches ("
          + ", ".join(f"{k} {v:,}" for k, v in sorted(by_label.items())) + ")")
    print(f"contact sheet  {Path(args.output) / 'contact_sheet.png'}")
    return 0


def _cmd_synth_scene(args: argparse.Namespace) -> int:
    from slicetrack.synth.scene import generate_scene

    progress = _Progress(not args.quiet)
    try:
        doc = generate_scene(args.output, preset=args.preset, seed=args.seed, noise_percent=args.noise,
                             density=args.density, outliers=args.outliers, progress=progress)
    finally:
        progress.close()
    print(f"{args.output}: {doc['scan']['points']:,} points, {len(doc['cylinders'])} truth cylinders, "
          f"{len(doc['distractors'])} distractors, {len(doc['stations'])} stations, {doc['seconds']:.1f} s")
    print(f"preview        {Path(args.output) / 'preview.png'}")
    return 0


def _cmd_synth_sequence(args: argparse.Namespace) -> int:
    from slicetrack.synth.sequence_gt import write_sequence_gt

    progress = _Progress(not args.quiet)
    try:
        path, gt, tracks = write_sequence_gt(args.scene, args.output, params=_slice_params(args),
                                             progress=progress)
    finally:
        progress.close()
    inv = sum(t.orientation == "invariant" for t in tracks)
    counting = int((gt.column("flag") == 1).sum())
    print(f"{path}: {len(tracks)} tracks ({inv} invariant, {len(tracks) - inv} variant), "
          f"{len(gt):,} boxes of which {counting:,} count")
    return 0


def _cmd_annotate(args: argparse.Namespace) -> int:
    from slicetrack.datasets.sequence import SequenceFolder

    if args.path is not None:
        p = Path(args.path)
        if p.is_dir():
            SequenceFolder(p)   # one clear line for a folder that is not a sequence
        elif p.exists():
            from slicetrack.datasets.clouds import open_cloud

            open_cloud(p)       # and for a file that is not a cloud, before any window opens
        else:
            raise SlicetrackError(f"{p}: no such file or folder")
    from slicetrack.app.main import run_annotate

    return run_annotate(args.path)


def _cmd_review(args: argparse.Namespace) -> int:
    from slicetrack.annotator.review import Review

    Review(args.out)                      # one clear line for a folder that is not a detection output
    if args.truth is not None:
        from slicetrack.datasets.cylinders_file import read_truth_cylinders

        read_truth_cylinders(args.truth)  # and for a truth file of the wrong schema
    from slicetrack.app.main import run_review

    return run_review(args.out, truth=args.truth)


def _cmd_train_detector(args: argparse.Namespace) -> int:
    from slicetrack.trainer.detector import DetectorTrainingParams, faithful, train_detector, train_strips

    if args.strips_only:
        if not args.sequences or args.faithful:
            raise SlicetrackError("train detector --strips-only: give the model's --sequences (not with --faithful)")
        progress = _Progress(not args.quiet)
        try:
            prov = train_strips(args.output, sequences=args.sequences, verifier_sequences=args.verifier_sequences,
                                params=DetectorTrainingParams(seed=args.seed, strip_flanges=args.strip_flanges,
                                                              strip_bends=args.strip_bends, contained=args.contained),
                                progress=progress)
        finally:
            progress.close()
        f = prov["validation"]["strips"]
        if "skipped" in f:
            print(f"{args.output}: no strip stage: {f['skipped']}")
            return 0
        h = f["held_out"]
        ctx = "with context trees" if f.get("context") else f"without context trees ({f.get('no_context', 'none')})"
        print(f"{args.output}: strip stage fitted in {prov['strips_seconds']:.0f} s on {f['examples']['positives']:,} "
              f"positives and {f['examples']['negatives']:,} negatives, {ctx}, threshold {f['threshold']:.3f}")
        print(_held_back(h["frames"], h))
        return 0
    if not args.patches and not args.sequences:
        raise SlicetrackError("train detector: give --patches, --sequences or both")
    params = DetectorTrainingParams(seed=args.seed, mining_rounds=args.mining_rounds,
                                    negatives_per_frame=args.negatives_per_frame,
                                    max_false_per_frame=args.max_false_per_frame, profiles=args.profiles,
                                    strip_flanges=args.strip_flanges, strip_bends=args.strip_bends,
                                    contained=args.contained)
    windows = None
    if args.faithful:
        params, windows = faithful(params)
    progress = _Progress(not args.quiet)
    try:
        prov = train_detector(args.output, patches=args.patches, sequences=args.sequences,
                              verifier_sequences=args.verifier_sequences, params=params, windows=windows,
                              progress=progress)
    finally:
        progress.close()
    v = prov.get("validation") or {}
    print(f"{args.output}: detector trained in {prov['trained_seconds']:.0f} s on "
          f"{prov['examples']['positives']:,} positives, {prov['examples']['negatives']:,} negatives "
          f"and {prov['mined_negatives']:,} mined")
    for name, f in (("", v), (" with strips", (v.get("strips") or {}).get("held_out"))):
        if f:
            print(_held_back(prov["held_out_frames"], f, name))
    return 0


def _held_back(frames: int, f: dict, name: str = "") -> str:
    """The line of a detector's held-back figures."""
    return (f"held back {frames} frames{name}: recall {f['recall']} (invariant {f['recall_invariant']}, "
            f"variant {f['recall_variant']}) at {f['false_per_frame']} false/frame")


def _cmd_train_tracker(args: argparse.Namespace) -> int:
    from slicetrack.trainer.tracker import TrackerTrainingParams, train_tracker_model

    params = TrackerTrainingParams(max_pass=args.max_pass, seed=args.seed)
    progress = _Progress(not args.quiet)
    try:
        rep = train_tracker_model(args.output, sequences=args.sequences, detector=args.detector,
                                  reuse_proposals=args.reuse_proposals, params=params, progress=progress)
    finally:
        progress.close()
    th, pos, off = rep["thresholds"], rep["positive_examples"], rep["offline_examples"]
    print(f"{Path(args.output) / 'tracker'}: trained in {rep['seconds']:.0f} s on {len(rep['sequences'])} sequences")
    print(f"thresholds  e0 {th['e0']:.2f} px   e1 {th['e1']:.3f}   e2 {th['e2']:.3f}   T {th['T']}   K {th['K']}")
    print(f"Positive SVM  {pos['positive']:,} positive / {pos['negative']:,} negative proposals, "
          f"training accuracy {pos['training_accuracy']}")
    print(f"Offline SVM   {off['total']:,} pairs ({off['bootstrap']:,} from gt tracks), "
          f"training accuracy {off['training_accuracy']}")
    for k, made in enumerate(rep["passes"], 1):
        print(f"pass {k}: {made['events']:,} associations decided, {made['wrong']} wrong, {made['missed']} missed")
    return 0


def _add_plane_option(p: argparse.ArgumentParser) -> None:
    from slicetrack.detection.windows import PLANE_BOX

    p.add_argument("--plane-box", type=_non_negative, default=PLANE_BOX, metavar="M",
                   help="place no window inside a surface seen face-on (a floor in a slab) that fills "
                   f"this square, m (default {PLANE_BOX:g}; 0: windows everywhere, as in training)")


def _non_negative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"{text}: must be >= 0")
    return v


def _cmd_detect(args: argparse.Namespace) -> int:
    from slicetrack.detection.pipeline import DetectParams, detect_cloud

    axes = tuple(a for a in args.axes.replace(" ", "").split("+") if a)
    params = DetectParams(axes=axes, slicing=_slice_params(args), plane_box=args.plane_box)
    progress = _Progress(not args.quiet)
    try:
        run = detect_cloud(args.cloud, args.output, model=args.model, params=params, progress=progress)
    finally:
        progress.close()
    r = run.run
    print(f"{args.output}: {len(run.cylinders)} cylinders from {r['input']['points']:,} points in "
          f"{run.timings['total']:.1f} s ({r['seconds_per_1e5_points']:.3f} s per 1e5 points)")
    print("  ".join(f"{k} {v:.1f} s" for k, v in run.timings.items() if k != "total"))
    for name, c in r["sequences"].items():
        print(f"seq-{name}: {c['frames']} frames, {c['proposals']:,} proposals, {c['tracks']} tracks, "
              f"{c['fitted']} cylinders fitted, {c['not_fitted']} tracks without one")
    print(f"cylinders  {Path(args.output) / 'cylinders.json'}   report  {Path(args.output) / 'report.png'}")
    return 0


def _cmd_evaluate_cylinders(args: argparse.Namespace) -> int:
    from slicetrack.evaluation.cylinders import evaluate_files, format_report

    axes = tuple(a for a in args.axes.split("+") if a)
    ev = evaluate_files(args.cylinders, args.truth, slicing_axes=axes, interval=args.interval)
    print(format_report(ev))
    return 0


def _cmd_evaluate_tracks(args: argparse.Namespace) -> int:
    from slicetrack.evaluation.tracks import evaluate_sequence_tracks, format_metrics

    m = evaluate_sequence_tracks(args.sequence, iou=args.iou)
    print(f"{args.sequence}: tracker results against gt")
    print(format_metrics(m))
    return 0


def _stage_table(stages: dict, frames: int) -> str:
    names = {"placed": "windows placed", "windows": "after snapping", "occupancy": "occupancy share",
             "edges": "edge support", "root": "root filter", "parts": "part-based score",
             "ferns": "fern ensemble", "verifier": "verifier", "nms": "after NMS",
             "strips": "strip candidates", "strips kept": "strips kept", "rings": "rings found",
             "merged": "after last NMS", "proposals": "proposals"}
    # the strips and rings are found apart from the windows: no share rejected (the proposals
    # are a share of the merged ones where boxes inside better ones are dropped)
    fresh = {"strips", "rings", "merged"} | (set() if "merged" in stages else {"proposals"})
    gt = stages.get("gt")
    lines = [f"{'stage':<18}{'windows':>14}{'per frame':>12}{'rejected':>10}"
             + (f"{'gt still covered':>18}" if gt else "")]
    prev = None
    for key, name in names.items():
        if key not in stages:
            continue
        n = stages[key]
        rej = f"{100 * (1 - n / prev):.1f} %" if prev and key not in fresh else ""
        cov = stages.get(f"covered_{key}")
        lines.append(f"{name:<18}{n:>14,}{n / max(frames, 1):>12,.1f}{rej:>10}"
                     + (f"{cov / gt:>18.3f}" if gt and cov is not None else ""))
        prev = n
    return "\n".join(lines)


def _cmd_proposals(args: argparse.Namespace) -> int:
    from slicetrack.detection.proposals import write_proposals

    progress = _Progress(not args.quiet)
    t0 = time.perf_counter()
    try:
        props, stages = write_proposals(args.sequence, model=args.model, plane=args.plane_box, progress=progress)
    finally:
        progress.close()
    from slicetrack.datasets.sequence import SequenceFolder

    frames = len(set(props.frame.tolist())) if len(props) else 0
    n_frames = max(1, SequenceFolder(args.sequence).frames)
    print(f"{Path(args.sequence) / 'det'}: {len(props):,} proposals on {frames} of {n_frames} frames "
          f"({len(props) / n_frames:.1f} per frame), {time.perf_counter() - t0:.1f} s")
    print(_stage_table(stages, n_frames))
    return 0


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def _cmd_evaluate_proposals(args: argparse.Namespace) -> int:
    from slicetrack.datasets.sequence import SequenceFolder
    from slicetrack.evaluation.proposals import evaluate_sequence, plot_curve, sequence_truth

    folder = SequenceFolder(args.sequence)
    truth = sequence_truth(folder, scene=args.scene)
    stages, threshold = None, None
    if args.model is not None:
        from slicetrack.detection.proposals import propose_sequence, sequence_detector

        detector, _ = sequence_detector(folder, args.model, plane=args.plane_box)
        threshold = detector.final_threshold
        progress = _Progress(not args.quiet)
        try:   # down to a zero fern score, for the whole curve
            counting = {f: t.boxes[t.flags == 1] for f, t in truth.items()}
            props, stages = propose_sequence(folder, detector, ferns_floor=0.0, truth=counting, progress=progress)
        finally:
            progress.close()
    else:
        if not (folder.path / "det" / "proposals.csv").exists():
            raise SlicetrackError(f"{folder.path / 'det' / 'proposals.csv'}: no proposals "
                                  "(run slicetrack proposals first, or give --model)")
        props = folder.read_proposals()
    ev = evaluate_sequence(truth, props, frames=list(range(1, folder.frames + 1)))
    at = ev.at(-float("inf") if threshold is None else threshold)
    big = ev.at(-float("inf") if threshold is None else threshold, min_radius=args.min_radius)
    print(f"{folder.path}: {at['frames']} frames, {at['gt']:,} counting gt boxes, "
          f"{at['false_per_frame']} false proposals per frame, precision {_fmt(at['precision'])}")
    print(f"{'recall (IoU >= 0.5)':<24}{'all':>8}{'invariant':>11}{'variant':>9}")
    print(f"{'every radius':<24}{_fmt(at['recall']):>8}{_fmt(at['recall_invariant']):>11}"
          f"{_fmt(at['recall_variant']):>9}")
    print(f"{'radius >= %g m' % args.min_radius:<24}{_fmt(big['recall']):>8}{_fmt(big['recall_invariant']):>11}"
          f"{_fmt(big['recall_variant']):>9}")
    print(f"{'radius band, m':<24}{'gt':>8}{'recall':>11}")
    for band, v in at["radius_bands"].items():
        if v["gt"]:
            print(f"{band:<24}{v['gt']:>8}{_fmt(v['recall']):>11}")
    if stages is not None:
        print(_stage_table(stages, folder.frames))
    plot = Path(args.plot) if args.plot else folder.path / "eval" / "proposals-pr.png"
    plot.parent.mkdir(parents=True, exist_ok=True)
    plot_curve(ev, plot, threshold=threshold, title=f"proposals on {folder.path.name}", min_radius=args.min_radius)
    print(f"precision-recall curve  {plot}")
    return 0


# ---------------------------------------------------------------------- parser
def _add_slicing_options(p: argparse.ArgumentParser, *, axis: bool = True) -> None:
    g = p.add_argument_group("slicing (paper 4.1; defaults of 7.1)")
    if axis:
        g.add_argument("--axis", default="z", help="slicing direction: x, y, z or nx,ny,nz (default z)")
    else:
        p.set_defaults(axis="z")
    g.add_argument("--interval", type=float, default=0.1, help="distance between slices, m (default 0.1)")
    g.add_argument("--half-width", type=float, default=0.035,
                   help="section neighbourhood: points within this of a slice plane, m (default 0.035)")
    g.add_argument("--pixel", type=float, default=0.01, help="pixel size, m (default 0.01)")
    g.add_argument("--render", choices=("log", "binary"), default="log",
                   help="point count to grey level (default log)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``slicetrack``."""
    parser = argparse.ArgumentParser(
        prog="slicetrack",
        description="Find cylinders in laser scans by slicing, tracking and detection (STD).")
    parser.add_argument("--version", action="version", version=f"slicetrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("info", help="print a point cloud's points, bounds, fields and origin")
    p.add_argument("cloud", help="PLY, PCD, LAS/LAZ, E57, XYZ/TXT/CSV or NPY file")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("slice", help="cut a cloud into a slice sequence folder")
    p.add_argument("cloud", help="point-cloud file")
    p.add_argument("-o", "--output", required=True, help="sequence folder to write")
    _add_slicing_options(p)
    p.add_argument("--chunk-points", type=int, default=None,
                   help="stream the file in chunks of this many points (default: only when it would not fit)")
    p.add_argument("--name", default=None, help="sequence name in seqinfo.ini (default: the folder name)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_slice)

    synth = sub.add_parser("synth", help="synthesise training patches, plants and their ground truth")
    ssub = synth.add_subparsers(dest="synth_command", metavar="WHAT", required=True)
    p = ssub.add_parser("patches", help="rotated-cut ingredient patches and negatives (paper 5.2.1)")
    p.add_argument("-o", "--output", required=True, help="patch folder to write")
    p.add_argument("--cylinders", type=int, default=60, help="synthetic cylinders (default 60)")
    p.add_argument("--per-cylinder", type=int, default=20, help="patches cut from each (default 20)")
    p.add_argument("--negatives", type=float, default=1.0, help="negatives per positive (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--angle-step", type=float, default=5.0, help="plane rotation step, degrees (default 5)")
    p.add_argument("--plane-step", type=float, default=0.01, help="plane position step, m (default 0.01)")
    p.add_argument("--axis-step", type=float, default=0.01, help="rotation-axis step, m (default 0.01)")
    p.add_argument("--pixel", type=float, default=0.01, help="pixel size, m (default 0.01)")
    p.add_argument("--half-width", type=float, default=0.035, help="section neighbourhood, m (default 0.035)")
    p.add_argument("--render", choices=("log", "binary"), default="log")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_synth_patches)

    p = ssub.add_parser("scene", help="a synthetic plant scanned from stations, with exact truth")
    p.add_argument("-o", "--output", required=True, help="scene folder to write")
    p.add_argument("--preset", default="small", help="small (< 1 M points), medium (~10 M) or large (> 100 M)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", type=float, default=1.0, help="noise, %% of the radius (0-10, default 1)")
    p.add_argument("--density", type=float, default=1.0, help="point-count multiplier (default 1)")
    p.add_argument("--outliers", type=float, default=0.002, help="fraction of outlier points (default 0.002)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_synth_scene)

    p = ssub.add_parser("sequence", help="slice a synthetic scene and write its gt/")
    p.add_argument("scene", help="scene folder (cloud.ply, scene.json)")
    p.add_argument("-o", "--output", required=True, help="sequence folder to write")
    _add_slicing_options(p)
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_synth_sequence)

    train = sub.add_parser("train", help="train the detector or the tracker")
    tsub = train.add_subparsers(dest="train_command", metavar="WHAT", required=True)
    p = tsub.add_parser("detector", help="fit the cascade of 5.2.2 on patches and labelled sequences")
    p.add_argument("--patches", nargs="+", default=[], metavar="DIR", help="patch folders (slicetrack synth patches)")
    p.add_argument("--sequences", nargs="+", default=[], metavar="SEQ", help="sequence folders with gt/ (SEQ:N: every N-th frame only)")
    p.add_argument("--verifier-sequences", nargs="+", default=[], metavar="SEQ",
                   help="more sequences with gt/ for the last stages only: the verifier (SEQ:N as above) and "
                        "the strip stage (every frame)")
    p.add_argument("-o", "--output", required=True, help="model folder to write (MODEL/detector/)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mining-rounds", type=int, default=1, help="rounds of hard-negative mining (default 1)")
    p.add_argument("--negatives-per-frame", type=int, default=40, help="random negatives per slice (default 40)")
    p.add_argument("--faithful", action="store_true",
                   help="the paper's cascade as it is: 7.1 windows (square, >= 40 px, exhaustive), no verifier, "
                        "no growing of arcs")
    p.add_argument("--profiles", action="store_true",
                   help="give the verifier occupancy profiles along and across each window too")
    p.add_argument("--max-false-per-frame", type=float, default=1.6,
                   help="the fern threshold leaves at most this many false proposals per held-back frame")
    p.add_argument("--strips-only", action="store_true",
                   help="keep the cascade of the model in -o and fit its strip stage only, on the same --sequences "
                        "and --verifier-sequences it was trained on (the result is the model trained whole)")
    p.add_argument("--strip-flanges", action="store_true",
                   help="cut strip candidates at flange collars too (not yet in the shipped model)")
    p.add_argument("--strip-bends", action="store_true",
                   help="propose strip candidates without their bent ends (elbows) too")
    p.add_argument("--contained", type=float, default=0.8, metavar="SHARE",
                   help="drop a proposal with this share of its box inside a larger, better one (default 0.8; 0: off)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_train_detector)

    p = tsub.add_parser("tracker", help="fit the MDP's Positive and Offline SVMs and thresholds (5.2.3-5.4.4)")
    p.add_argument("--detector", default=None, help="model whose detector makes the proposals (default: shipped)")
    p.add_argument("--sequences", nargs="+", required=True, metavar="SEQ", help="sequence folders with gt/")
    p.add_argument("-o", "--output", required=True, help="model folder to write (MODEL/tracker/, MODEL/detector/)")
    p.add_argument("--reuse-proposals", action="store_true",
                   help="use each sequence's det/ files when present instead of running the detector")
    p.add_argument("--max-pass", type=int, default=2, help="passes of the mistake-driven loop (default 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_train_tracker)

    p = sub.add_parser("proposals", help="detect ingredients on every slice: SEQ/det/det.txt and proposals.csv")
    p.add_argument("sequence", help="sequence folder")
    p.add_argument("--model", default=None, help="model folder (default: the shipped model)")
    _add_plane_option(p)
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_proposals)

    evaluate = sub.add_parser("evaluate", help="score proposals (and, later, tracks and cylinders) against gt")
    esub = evaluate.add_subparsers(dest="evaluate_command", metavar="WHAT", required=True)
    p = esub.add_parser("proposals", help="recall at IoU >= 0.5, false proposals per frame, stages, PR curve")
    p.add_argument("sequence", help="sequence folder with gt/ (and det/ unless --model is given)")
    p.add_argument("--model", default=None,
                   help="run this model (the whole curve and the stage table) instead of reading det/")
    p.add_argument("--scene", default=None, help="scene folder for radii (default: beside the sliced cloud)")
    p.add_argument("--min-radius", type=float, default=0.03, help="the target's radius floor, m (default 0.03)")
    p.add_argument("--plot", default=None, help="curve PNG (default SEQ/eval/proposals-pr.png)")
    _add_plane_option(p)
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_evaluate_proposals)

    p = esub.add_parser("cylinders", help="recall, error and precision of cylinders against truth (7.2)")
    p.add_argument("cylinders", help="cylinders.json or .csv (or a detection output folder)")
    p.add_argument("truth", help="a synthetic scene.json, or a reviewed cylinders.json/.csv")
    p.add_argument("--axes", default="z", help="slicing axes for 'crosses 4 frames', joined by + (default z)")
    p.add_argument("--interval", type=float, default=0.1, help="slice interval, m (default 0.1)")
    p.set_defaults(func=_cmd_evaluate_cylinders)

    p = esub.add_parser("tracks", help="MOT metrics (MOTA, IDF1, HOTA) of SEQ/results against SEQ/gt")
    p.add_argument("sequence", help="sequence folder with gt/ and results/")
    p.add_argument("--iou", type=float, default=0.5, help="match threshold (default 0.5)")
    p.set_defaults(func=_cmd_evaluate_tracks)

    p = sub.add_parser("detect", help="find the cylinders of a cloud: slice, propose, track, recover")
    p.add_argument("cloud", help="PLY, PCD, LAS/LAZ, E57, XYZ/TXT/CSV or NPY file")
    p.add_argument("-o", "--output", required=True, help="detection output folder")
    p.add_argument("--model", default=None, help="model folder (default: the shipped model)")
    p.add_argument("--axes", default="z", help="slicing axes joined by +: z, z+x+y, or directions "
                   "nx,ny,nz (default z)")
    _add_slicing_options(p, axis=False)
    _add_plane_option(p)
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_detect)

    p = sub.add_parser("annotate", help="the annotation window on a sequence folder (or a cloud it slices)")
    p.add_argument("path", nargs="?", help="sequence folder, or a point cloud (a slicing dialog comes first)")
    p.set_defaults(func=_cmd_annotate)

    p = sub.add_parser("review", help="review a detection output: accept, reject and correct its cylinders")
    p.add_argument("out", help="the output folder of `slicetrack detect`")
    p.add_argument("--truth", default=None, help="compare with a truth: scene.json or a reviewed cylinders.json/.csv")
    p.set_defaults(func=_cmd_review)

    p = sub.add_parser("demo", help="make the demo cloud, slice it, detect its cylinders and score them")
    p.add_argument("-o", "--output", default="demo-output", help="folder to write (default ./demo-output)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--axes", default="z", help="slicing axes of the detection, joined by + (default z)")
    p.add_argument("--slice-only", action="store_true", help="only the cloud, its z sequence and the contact sheet")
    _add_slicing_options(p)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``slicetrack``; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "chunk_points", None) is not None and args.chunk_points < 1:
        parser.error(f"--chunk-points {args.chunk_points}: must be at least 1")
    try:
        return args.func(args)
    except SlicetrackError as exc:
        print(f"slicetrack: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("slicetrack: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
