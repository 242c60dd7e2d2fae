"""``slicetrack detect CLOUD -o OUT``: slice, propose, track, recover, and write the detection output.

The output folder is the contract's (DESIGN.md section 3): ``cylinders.json``, ``cylinders.csv``,
``labels.ply``, ``cylinders.obj``, ``report.png``, ``run.json`` and one sequence folder per slicing
axis (``seq-z/``, ``seq-x/``, ...) with its ``det/`` and ``results/``. With several axes, the
cylinders found along each are fused by the recovery's fragment rule (a pipe seen along two axes
is one cylinder, fitted again on the points of both).
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from slicetrack import __version__
from slicetrack.datasets.clouds import open_cloud
from slicetrack.datasets.cylinders_file import write_cylinders_csv, write_cylinders_json
from slicetrack.datasets.hashing import file_hash
from slicetrack.datasets.ply import write_ply
from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.detection.heap import give_back
from slicetrack.detection.mdp import MDPTracker, write_results
from slicetrack.detection.proposals import default_model_dir, propose_sequence, sequence_detector
from slicetrack.detection.recovery import Recovered, RecoveryParams, fuse_and_check, recover_sequence
from slicetrack.detection.tracker_files import load_tracker
from slicetrack.detection.windows import PLANE_BOX
from slicetrack.errors import CloudFormatError, EmptyCloudError, ParameterError, SequenceError
from slicetrack.geometry.cylinders import Cylinder
from slicetrack.slicing.params import SliceParams, parse_axis

__all__ = ["DetectParams", "DetectionRun", "detect_cloud", "axis_name"]


@dataclass(frozen=True)
class DetectParams:
    """Options of ``slicetrack detect``.

    Parameters
    ----------
    axes : tuple of str
        Slicing directions (``"z"``, ``"x"``, ``"y"`` or ``"nx,ny,nz"``); one sequence each.
    slicing : SliceParams
        Interval, half width, pixel and rendering (its axis is replaced by each of ``axes``).
    recovery : RecoveryParams
    min_frames : int
        A cloud whose extent along an axis gives fewer frames than this is refused.
    workers : int, optional
        Slices scored at once by the proposal stage (threads; the same proposals whatever the
        number). Default: the machine's cores, at most 2; 1 uses least memory.
    proposal_memory : float, optional
        Bytes the proposals' threads may hold at once in the regions they score and their strip
        stages, as a multiple of the xyz array (12 bytes a point), by the estimates of
        :func:`~slicetrack.detection.memory_gate.region_working_set` and
        :func:`~slicetrack.detection.memory_gate.strip_working_set`: each waits while it would not
        fit beside the other threads' (one always runs; the proposals are the same). On medium
        plant 12 (10 M points) a limit of 0.75 took the proposals' peak from 3.04x to 1.76x the
        xyz array at the same speed. Measured on
        2026-12-21 with the code of that day, whole detections: no limit 79 s at a peak of 2.04x,
        1.25 82 s at 1.81x, 1.0 84 and 89 s at 1.73x and 1.76x, 0.75 93 s at 1.77x (a thread
        waited 14 of 32 s of proposals on 60 frames); so 1.0. None: no limit.
    plane_box : float
        Metres: no window is placed inside a surface a slice sees face-on that fills a square this
        size (a floor or a deck in a slab; :func:`~slicetrack.detection.windows.plane_interior`).
        0 places windows everywhere, as the models' training does. A floor in a slab of medium plant
        12 at 3 % noise made 10.4 M windows in its slice, 2.7 M with the default 1.5 m box (one
        proposal either way). On the thirteen medium benchmark scenes the cylinders are the same with
        and without, and so are the proposals but in three of 1,579 frames.
    keep_cloud : bool
        Keep the cloud in memory from slicing to recovery. By default it is let go once sliced
        (the proposals and the tracking read only the images) and read again for the recovery: one
        more read of the file (0.7 s of the medium plant's 120 s) for the xyz array's worth of
        memory at the proposals' peak.
    """

    axes: tuple[str, ...] = ("z",)
    slicing: SliceParams = field(default_factory=SliceParams)
    recovery: RecoveryParams = field(default_factory=RecoveryParams)
    min_frames: int = 2
    workers: int | None = None
    proposal_memory: float | None = 1.0
    plane_box: float = PLANE_BOX
    keep_cloud: bool = False

    def __post_init__(self) -> None:
        if self.proposal_memory is not None and not self.proposal_memory > 0:
            raise ParameterError(f"proposal memory {self.proposal_memory}: must be positive (or None: no limit)")
        if not self.axes:
            raise ParameterError("detect needs at least one slicing axis")
        if not self.plane_box >= 0:
            raise ParameterError(f"plane box {self.plane_box} m: must be >= 0 (0: off)")
        if self.workers is not None and self.workers < 1:
            raise ParameterError(f"workers {self.workers}: must be at least 1")
        for a in self.axes:
            parse_axis(a)


@dataclass(frozen=True, eq=False)
class DetectionRun:
    """What ``detect`` produced.

    Attributes
    ----------
    cylinders : list of Cylinder
    labels : (N,) int32
    timings : dict of str to float
        Seconds per stage (read, slice, proposals, tracking, recovery, write).
    out : Path
    run : dict
        The ``run.json`` document.
    """

    cylinders: list[Cylinder]
    labels: np.ndarray
    timings: dict
    out: Path
    run: dict


def axis_name(axis: str) -> str:
    """Folder suffix of a slicing axis: ``z`` for ``"z"``, ``0.71_0_0.71`` for a direction."""
    a = str(axis).strip().lower()
    if a in ("x", "y", "z"):
        return a
    return "_".join(f"{float(v):g}" for v in parse_axis(a))


def detect_cloud(cloud_path: str | Path, out: str | Path, *, model: str | Path | None = None,
                 params: DetectParams | None = None,
                 progress: Callable[[str, int, int], None] | None = None) -> DetectionRun:
    """The whole pipeline on one cloud file.

    Parameters
    ----------
    cloud_path : str or Path
        Any cloud format slicetrack reads.
    out : str or Path
        The detection output folder (created; sequence folders inside are replaced when they hold
        the same cloud and parameters).
    model : str or Path, optional
        A full model (``MODEL/detector``, ``MODEL/tracker``); the shipped one when None.
    params : DetectParams, optional
    progress : callable, optional
        ``progress(stage, done, total)`` for the stages read, slicing, proposals, tracking, recovery,
        write (read again before the recovery unless ``params.keep_cloud``).

    Returns
    -------
    DetectionRun

    Raises
    ------
    SlicetrackError
        Unreadable cloud, a cloud too small to slice, a mismatched or corrupt model.
    """
    from slicetrack.slicing.files import slice_file

    params = params or DetectParams()
    out = Path(out)
    model_dir = Path(model) if model is not None else default_model_dir()
    tracker_model, tracker_doc = load_tracker(model_dir)         # model errors before any work
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    reader = open_cloud(cloud_path)
    stamp = _stamp(cloud_path)
    cloud = reader.read_xyz()
    give_back()                          # the read's chunk buffers (a quarter of the xyz array), before slicing
    n_points = len(cloud)
    if n_points == 0:
        raise EmptyCloudError(f"{cloud_path}: no points")
    timings["read"] = time.perf_counter() - t0

    def read_again() -> PointCloud:
        """The cloud read again for the recovery, refused when the file changed meanwhile."""
        give_back()                          # what the stage before freed, before the xyz array is made
        t = time.perf_counter()
        if progress:
            progress("read", 0, 1)
        if _stamp(cloud_path) != stamp:
            raise CloudFormatError(f"{cloud_path}: the file changed while it was being detected on")
        again = open_cloud(cloud_path).read_xyz()
        if len(again) != n_points:           # pragma: no cover - caught by the stamp
            raise CloudFormatError(f"{cloud_path}: {len(again):,} points read again, {n_points:,} before")
        timings["read"] += time.perf_counter() - t
        give_back()                          # the read's chunk buffers (a quarter of the xyz array)
        if progress:
            progress("read", 1, 1)
        return again

    out.mkdir(parents=True, exist_ok=True)
    recovered: list[Recovered] = []
    failures: list[Recovered] = []
    sequences = {}
    counts = {}
    for axis in params.axes:
        name = axis_name(axis)
        sp = replace(params.slicing, axis=parse_axis(axis))
        t = time.perf_counter()
        if cloud is None:
            cloud = read_again()
        seq_path, result = slice_file(cloud_path, out / f"seq-{name}", params=sp, cloud=cloud, progress=progress)
        timings[f"slice {name}"] = time.perf_counter() - t
        # the slices' pixels (4 bytes an in-slice point, a quarter of the xyz array) only made the
        # images, and their points are read back from points.npz for the recovery: the proposals
        # and the tracking read only the images (the index held through them was 0.27 times the
        # xyz array at the proposals' peak, on medium plant 12)
        m = result.mapping
        del result
        if m.frames < params.min_frames:
            raise EmptyCloudError(f"{cloud_path}: {m.frames} frames of {sp.interval} m along {name} "
                                  f"(the cloud spans {m.c_max - m.c_min:.3f} m): too small to slice")
        folder = SequenceFolder(seq_path)
        detector, _ = sequence_detector(folder, model_dir, plane=params.plane_box)
        if not params.keep_cloud:
            cloud = None                        # the proposals and the tracking read only the images
        give_back()
        t = time.perf_counter()
        budget = None if params.proposal_memory is None else params.proposal_memory * 12.0 * n_points
        props, stages = propose_sequence(folder, detector, progress=progress, workers=params.workers, memory=budget)
        folder.write_det(props)
        timings[f"proposals {name}"] = time.perf_counter() - t
        give_back()                             # the threads' arenas, before the tracking's own peak
        t = time.perf_counter()
        res = MDPTracker(tracker_model).track(folder.read_image, folder.frames, props, progress=progress)
        timings[f"tracking {name}"] = time.perf_counter() - t
        # the tracker's frames (K + T + 2 slices kept for association, 0.4 times the xyz array of a
        # medium plant) stayed in the heap beneath the cloud read again and the recovery
        give_back()
        if cloud is None:
            cloud = read_again()
        t = time.perf_counter()
        offsets, indices = folder.point_index()
        if len(offsets) != m.frames + 1 or (len(indices) and int(indices.max()) >= n_points):
            raise SequenceError(f"{folder.path / 'points.npz'}: no longer the index of {cloud_path}'s slices")
        good, bad = recover_sequence(res.tracks, cloud.xyz, m, offsets, indices,
                                     params=params.recovery, sequence=name, progress=progress)
        timings[f"recovery {name}"] = time.perf_counter() - t
        del offsets, indices                    # the slices' index (4 bytes a point in a slab): read no more
        give_back()
        recovered += good
        failures += bad
        sequences[name] = (folder, res)
        counts[name] = {"frames": m.frames, "proposals": len(props), "tracks": len(res.tracks),
                        "fitted": len(good), "not_fitted": len(bad), **res.counts}
    t = time.perf_counter()
    cylinders, labels, cyl_of, failures = fuse_and_check(recovered, failures, cloud.xyz, cloud.origin,
                                                         params.recovery)
    timings["fusion"] = time.perf_counter() - t
    t = time.perf_counter()
    for name, (folder, res) in sequences.items():
        write_results(folder, res, cylinder_of={tid: cid for (seq, tid), cid in cyl_of.items() if seq == name})
    source = {"path": str(Path(cloud_path).resolve()), "format": reader.format, "points": int(n_points),
              "dropped": int(cloud.dropped), "hash": file_hash(cloud_path)}
    write_cylinders_json(out / "cylinders.json", cylinders, meta={"units": "m", "source": source})
    write_cylinders_csv(out / "cylinders.csv", cylinders)
    write_ply(out / "labels.ply", cloud, extra={"cylinder": labels})
    write_obj(out / "cylinders.obj", cylinders)
    timings["write"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    run = {
        "slicetrack": __version__, "python": platform.python_version(), "input": source,
        "model": {"path": str(model_dir), "tracker": tracker_doc.get("provenance", {}).get("thresholds")},
        "parameters": {"axes": list(params.axes), "slicing": params.slicing.to_json()
                       if hasattr(params.slicing, "to_json") else _plain(asdict(params.slicing)),
                       "recovery": _plain(asdict(params.recovery)), "plane_box": params.plane_box},
        "timings_s": {k: round(v, 3) for k, v in timings.items()},
        "seconds_per_1e5_points": round(timings["total"] / n_points * 1e5, 4),
        "sequences": counts, "cylinders": len(cylinders),
        "not_fitted": [{"sequence": r.sequence, "tracks": list(r.tracks), "reason": r.reason} for r in failures],
        "versions": _versions(),
    }
    (out / "run.json").write_text(json.dumps(run, indent=1), encoding="utf-8")
    from slicetrack.detection.report import write_report

    write_report(out / "report.png", cloud.xyz, cloud.origin, labels, cylinders, timings,
                 title=f"{Path(cloud_path).name}: {len(cylinders)} cylinders")
    return DetectionRun(cylinders, labels, timings, out, run)


def _stamp(path: str | Path) -> tuple[int, int]:
    """What tells a file changed: its size and modification time (ns)."""
    st = Path(path).stat()
    return st.st_size, st.st_mtime_ns


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def _versions() -> dict:
    import importlib.metadata as md

    out = {}
    for name in ("numpy", "scipy", "opencv-python-headless", "scikit-learn", "numba", "trimesh"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            pass
    return out


def write_obj(path: str | Path, cylinders: list[Cylinder], *, sections: int = 24) -> Path:
    """All cylinders as one OBJ mesh (trimesh), one group per cylinder named by its id."""
    import trimesh

    path = Path(path)
    scene = trimesh.Scene()
    for c in cylinders:
        seg = np.stack([np.asarray(c.p0, float), np.asarray(c.p1, float)])
        mesh = trimesh.creation.cylinder(radius=float(c.radius), segment=seg, sections=sections)
        scene.add_geometry(mesh, geom_name=f"cylinder_{c.id}", node_name=f"cylinder_{c.id}")
    path.parent.mkdir(parents=True, exist_ok=True)
    text = scene.export(file_type="obj") if cylinders else "# no cylinders\n"
    path.write_text(text if isinstance(text, str) else text.decode(), encoding="utf-8")
    return path
