"""``slicetrack synth sequence``: slice a synthetic scene and write its exact ground truth.

One track per truth cylinder that leaves points in some frame: in every such frame, the box of its
points (DESIGN.md: left = c0 + 1, top = r0 + 1, width = c1 - c0 + 1, height = r1 - r0 + 1), flag 0
when the ingredient is too small to count (fewer than 20 points, or under 3 pixels across), and the
visibility: the fraction of the arc the cylinder would show in that frame, unoccluded and intact,
that its points do cover (36 bins of 10 degrees about its axis). ``gt/tracks.csv`` gives each
track its orientation (angle to the slicing axis <= 70 degrees: invariant) and its cylinder id;
every box is exact, so every row is listed in ``gt/keyframes.csv``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from slicetrack.datasets.mot import MotTable
from slicetrack.datasets.ply import PlyReader
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.datasets import sidecars
from slicetrack.errors import SequenceError
from slicetrack.geometry.orientation import orientation_of
from slicetrack.geometry.sampling import orthonormal_frame
from slicetrack.slicing.files import slice_file
from slicetrack.slicing.mapping import SliceMapping
from slicetrack.slicing.params import SliceParams
from slicetrack.slicing.slicer import SliceResult

__all__ = ["write_sequence_gt", "sequence_ground_truth", "MIN_POINTS", "MIN_PIXELS", "ARC_BINS"]

MIN_POINTS = 20
MIN_PIXELS = 3
ARC_BINS = 36


def _expected_bins(cyl: dict, mapping: SliceMapping) -> np.ndarray:
    """(frames, ARC_BINS) bool: which arc bins of the ideal cylinder cross each frame's slab."""
    p0 = np.asarray(cyl["p0"], float) - mapping.origin
    p1 = np.asarray(cyl["p1"], float) - mapping.origin
    r = float(cyl["radius"])
    e1, e2, w = orthonormal_frame(p1 - p0)
    d = mapping.axis
    phi = (np.arange(ARC_BINS) + 0.5) * 2 * np.pi / ARC_BINS
    c_start = p0 @ d + r * (np.cos(phi) * (e1 @ d) + np.sin(phi) * (e2 @ d))   # c of each surface line at h = 0
    c_end = c_start + np.linalg.norm(p1 - p0) * (w @ d)
    lo, hi = np.minimum(c_start, c_end), np.maximum(c_start, c_end)
    ci = mapping.c_min + np.arange(1, mapping.frames + 1) * mapping.interval
    hw = mapping.half_width
    return (ci[:, None] >= lo[None, :] - hw) & (ci[:, None] <= hi[None, :] + hw)


def sequence_ground_truth(result: SliceResult, instance: np.ndarray, coords: Callable[[np.ndarray], np.ndarray],
                          scene: dict) -> tuple[MotTable, list[sidecars.TrackInfo], np.ndarray]:
    """The gt of a sliced scene.

    Parameters
    ----------
    result : SliceResult
    instance : (N,) int
        Instance of every point of the cloud (0 for distractors).
    coords : callable
        ``coords(indices)``: (m, 3) coordinates of those points relative to the mapping's origin
        (for the visibility arcs; called per frame, so the cloud need not be in memory).
    scene : dict
        ``scene.json``.

    Returns
    -------
    gt : MotTable
    tracks : list of TrackInfo
    keyframes : (n, 2) int64
    """
    m = result.mapping
    cylinders = {int(c["id"]): c for c in scene["cylinders"]}
    frames_out, ids_out, boxes, flags, vis = [], [], [], [], []
    frames_of: dict[int, list[int]] = {}
    expected = {}
    for frame in range(1, m.frames + 1):
        idx = result.frame_indices(frame)
        inst = instance[idx]
        keep = inst > 0
        if not keep.any():
            continue
        idx, inst = idx[keep], inst[keep]
        cols, rows = result.frame_pixels(frame)
        cols, rows = cols[keep], rows[keep]
        order = np.argsort(inst, kind="stable")
        inst, cols, rows, idx = inst[order], cols[order], rows[order], idx[order]
        xyz = coords(idx)
        starts = np.flatnonzero(np.r_[True, inst[1:] != inst[:-1]])
        ends = np.r_[starts[1:], len(inst)]
        c0, c1 = np.minimum.reduceat(cols, starts), np.maximum.reduceat(cols, starts)
        r0, r1 = np.minimum.reduceat(rows, starts), np.maximum.reduceat(rows, starts)
        for j, (s, e) in enumerate(zip(starts, ends)):
            k = int(inst[s])
            cyl = cylinders.get(k)
            if cyl is None:
                raise SequenceError(f"points of instance {k} but no such cylinder in scene.json")
            w_px, h_px = int(c1[j] - c0[j] + 1), int(r1[j] - r0[j] + 1)
            n = int(e - s)
            if k not in expected:
                expected[k] = _expected_bins(cyl, m)
            seen = _arc_bins(xyz[s:e], cyl, m)
            want = expected[k][frame - 1]
            visibility = float((seen & want).sum() / want.sum()) if want.any() else float(seen.mean())
            frames_out.append(frame)
            ids_out.append(k)
            boxes.append((c0[j] + 1, r0[j] + 1, w_px, h_px))
            flags.append(1 if n >= MIN_POINTS and max(w_px, h_px) >= MIN_PIXELS else 0)
            vis.append(round(visibility, 4))
            frames_of.setdefault(k, []).append(frame)
    # track ids 1..T in cylinder order
    track_of = {k: t for t, k in enumerate(sorted(frames_of), start=1)}
    ids = np.array([track_of[k] for k in ids_out], dtype=np.int64)
    gt = MotTable.gt(np.asarray(frames_out), ids, np.asarray(boxes, float).reshape(-1, 4),
                     flag=np.asarray(flags), visibility=np.asarray(vis))
    tracks = []
    for k, t in track_of.items():
        cyl = cylinders[k]
        axis = np.asarray(cyl["p1"], float) - np.asarray(cyl["p0"], float)
        tracks.append(sidecars.TrackInfo(t, orientation_of(axis, m.axis), k, cyl.get("kind", "")))
    keyframes = np.stack([gt.frame, gt.ids], axis=1) if len(gt) else np.zeros((0, 2), np.int64)
    return gt, tracks, keyframes


def _arc_bins(points: np.ndarray, cyl: dict, mapping: SliceMapping) -> np.ndarray:
    """(ARC_BINS,) bool: the arc bins the points of one cylinder cover."""
    p0 = np.asarray(cyl["p0"], float) - mapping.origin
    p1 = np.asarray(cyl["p1"], float) - mapping.origin
    e1, e2, _ = orthonormal_frame(p1 - p0)
    q = np.asarray(points, float) - p0
    phi = np.arctan2(q @ e2, q @ e1) % (2 * np.pi)
    bins = np.minimum((phi / (2 * np.pi) * ARC_BINS).astype(int), ARC_BINS - 1)
    out = np.zeros(ARC_BINS, bool)
    out[bins] = True
    return out


def write_sequence_gt(
    scene_dir: str | Path,
    out: str | Path,
    *,
    params: SliceParams | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> tuple[Path, MotTable, list[sidecars.TrackInfo]]:
    """Slice ``scene_dir/cloud.ply`` into the sequence ``out`` with its ``gt/``.

    Raises
    ------
    SequenceError
        ``scene_dir`` is not a scene folder.
    """
    scene_dir = Path(scene_dir)
    ply, doc = scene_dir / "cloud.ply", scene_dir / "scene.json"
    if not ply.exists() or not doc.exists():
        raise SequenceError(f"{scene_dir}: not a scene folder (needs cloud.ply and scene.json)")
    try:
        scene = json.loads(doc.read_text(encoding="utf-8"))
        scene["cylinders"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise SequenceError(f"{doc}: not a scene description ({exc})") from None
    reader = PlyReader(ply)
    if "instance" not in reader.properties:
        raise SequenceError(f"{ply}: has no 'instance' property")
    if progress:
        progress("read", 0, 1)
    cloud = reader.read_xyz()
    instance = reader.read_columns(["instance"])["instance"].astype(np.int32, copy=False)
    if progress:
        progress("read", 1, 1)
    written: dict = {}

    def add_gt(stage: Path, result: SliceResult) -> None:
        def coords(idx: np.ndarray) -> np.ndarray:   # the mapping's origin is the cloud's
            return cloud.xyz[idx].astype(np.float64)

        if progress:
            progress("truth", 0, 1)
        gt, tracks, keyframes = sequence_ground_truth(result, instance, coords, scene)
        folder = SequenceFolder(stage)
        folder.write_gt(gt, tracks, keyframes=keyframes)
        written.update(gt=gt, tracks=tracks)
        if progress:
            progress("truth", 1, 1)

    path, _ = slice_file(ply, out, params=params, progress=progress, extras=add_gt, cloud=cloud)
    return path, written["gt"], written["tracks"]
