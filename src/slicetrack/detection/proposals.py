"""Proposals of a whole sequence: ``slicetrack proposals SEQ [--model MODEL]``.

Writes ``SEQ/det/det.txt`` and ``SEQ/det/proposals.csv`` (the same rows in the same order, the
second with orientation labels). The model is the one shipped in the package unless one is named;
a sequence rendered at another pixel size or grey mapping than the model's is refused.
"""

from __future__ import annotations

import os

from collections.abc import Callable
from importlib import resources
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.datasets.sidecars import Proposals
from slicetrack.detection.cascade import CascadeDetector
from slicetrack.detection.detector_files import check_rendering, load_detector
from slicetrack.detection.heap import trim_heap
from slicetrack.detection.memory_gate import MemoryGate
from slicetrack.detection.windows import PLANE_BOX
from slicetrack.errors import ModelError, ParameterError, SequenceError
from slicetrack.geometry.boxes import iou_matrix
from slicetrack.slicing.mapping import SliceMapping

__all__ = ["default_model_dir", "sequence_detector", "propose_sequence", "write_proposals"]


def default_model_dir() -> Path:
    """The model shipped in the package (``slicetrack/models/default``)."""
    path = Path(str(resources.files("slicetrack") / "models" / "default"))
    if not (path / "model.json").exists():
        raise ModelError(f"{path}: the shipped model is missing from this installation")
    return path


def sequence_detector(folder: SequenceFolder, model: str | Path | None = None, *,
                      plane: float | None = None) -> tuple[CascadeDetector, dict]:
    """The detector of ``model`` (the shipped one when None), checked against the sequence's rendering.

    ``plane`` (metres) places no window inside a surface the slice sees face-on that fills that box
    (:func:`~slicetrack.detection.windows.plane_interior`; 0: windows everywhere); None keeps the
    model's own placement, as its training saw it (the tracker's training reads proposals so)."""
    model_dir = Path(model) if model is not None else default_model_dir()
    detector, doc = load_detector(model_dir)
    mapping = SliceMapping.from_json(folder.slices_json(), where=str(folder.path / "slices.json"))
    check_rendering(doc, pixel=mapping.pixel, render=mapping.render.to_json(), where=str(folder.path))
    if plane is not None:
        detector = detector.with_windows(detector.windows.with_plane(plane, mapping.pixel))
    return detector, doc


def propose_sequence(folder: SequenceFolder, detector: CascadeDetector, *, ferns_floor: float | None = None,
                     frames: list[int] | None = None, truth: dict[int, np.ndarray] | None = None,
                     progress: Callable[[str, int, int], None] | None = None,
                     workers: int | None = None, memory: float | None = None) -> tuple[Proposals, dict]:
    """Run the detector on every frame.

    Parameters
    ----------
    workers : int, optional
        Frames scored at once on threads (the compiled stages release the GIL; the results are the
        same as one at a time, in frame order). Default: the machine's cores, at most 2. While the
        frames are scored, BLAS runs on one thread: its products here are small (a chunk's root
        scores), and its idle threads spinning for work took the cores from the scoring threads
        (24 frames of a medium plant on 2 cores: 12.4 -> 9.3 s, 24 -> 17 s of CPU time).
    memory : float, optional
        Bytes the regions and strip stages run at once on the threads may hold together, by the
        estimates of :func:`~slicetrack.detection.memory_gate.region_working_set` and
        :func:`~slicetrack.detection.memory_gate.strip_working_set`: each waits for the others
        while it would not fit beside them (one always runs; the proposals are the same). None:
        no limit.
    truth : dict of int to (k, 4) arrays, optional
        Counting gt boxes per frame: ``stages`` then also counts, per stage, the gt boxes that a
        window surviving it still covers at IoU >= 0.5 (keys ``covered_<stage>``).

    Returns
    -------
    proposals : Proposals
        Rows by frame, best score first within a frame.
    stages : dict of str to int
        Windows entering each cascade stage, summed over the frames.
    """
    frames = list(range(1, folder.frames + 1)) if frames is None else frames
    fr, bx, sc, orient, stages = [], [], [], [], {}
    workers = min(2, os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise ParameterError(f"workers {workers}: must be at least 1")

    gate = MemoryGate(memory if workers > 1 else None)

    def score(f: int):
        # all the windows' scores only for the stage table against the gt; else only those a
        # decision reads, and once decided not even those: a finished frame waiting for the one
        # before it held its image, its occupancy integral and its scores (20-40 MB a slice)
        det, s = detector.detect_with_scores(folder.read_image(f), ferns_floor=ferns_floor,
                                             compact=truth is None, gate=gate)
        # the stage table is the detector's at its own thresholds, whatever the floor
        at_t = det if ferns_floor is None else detector.decide(s)
        if truth is None:
            s = None
        if workers > 1:
            trim_heap()            # this thread's arena keeps no slice's freed pages for the next
        return det, at_t, s

    with threadpool_limits(limits=1, user_api="blas"):
        for k, (f, (det, at_t, s)) in enumerate(_in_order(score, frames, workers)):
            gt = None if truth is None else truth.get(f)
            if gt is not None and len(gt):
                stages["gt"] = stages.get("gt", 0) + len(gt)
                alive = detector.survivors(s)
                # after NMS: the cascade's own proposals (a strip's part score is NaN); then all of them
                final = {"nms": np.isfinite(at_t.part_scores)}
                if detector.strips is not None:
                    final["proposals"] = np.ones(len(at_t.boxes), bool)
                for name, mask in [*alive.items(), *final.items()]:
                    w = at_t.boxes[mask] if name in final else s["windows"][mask]
                    n = int((iou_matrix(gt, w).max(axis=1) >= 0.5).sum()) if len(w) else 0
                    stages[f"covered_{name}"] = stages.get(f"covered_{name}", 0) + n
            order = np.argsort(-det.scores, kind="stable")
            fr.append(np.full(len(order), f, np.int64))
            bx.append(det.boxes[order])
            sc.append(det.scores[order])
            orient += [det.orientation[i] for i in order]
            for key, v in at_t.stages.items():
                stages[key] = stages.get(key, 0) + v
            if progress:
                progress("proposals", k + 1, len(frames))
    if not frames:
        raise SequenceError(f"{folder.path}: no frames")
    props = Proposals(np.concatenate(fr), np.concatenate(bx).reshape(-1, 4), np.concatenate(sc), tuple(orient))
    return props, stages


def _in_order(fn, items: list, workers: int):
    """``(item, fn(item))`` in the order of ``items``, computed on ``workers`` threads with at most
    two items per worker in flight (finished frames never pile up in memory)."""
    if workers <= 1 or len(items) <= 1:
        for it in items:
            yield it, fn(it)
        return
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(workers, thread_name_prefix="proposals") as ex:
        pending: deque = deque()
        it = iter(items)
        for x in it:
            pending.append((x, ex.submit(fn, x)))
            if len(pending) >= 2 * workers:
                break
        while pending:
            x, fut = pending.popleft()
            nxt = next(it, None)
            if nxt is not None:
                pending.append((nxt, ex.submit(fn, nxt)))
            yield x, fut.result()


def write_proposals(seq: str | Path, *, model: str | Path | None = None, plane: float = PLANE_BOX,
                    progress: Callable[[str, int, int], None] | None = None) -> tuple[Proposals, dict]:
    """Detect on every frame of ``seq`` and write its ``det/`` files (``plane`` as
    :func:`sequence_detector`'s)."""
    folder = SequenceFolder(seq)
    missing = folder.check_images()
    if missing:
        raise SequenceError(f"{folder.path}: {len(missing)} of {folder.frames} images missing "
                            f"(first: frame {missing[0]})")
    detector, _ = sequence_detector(folder, model, plane=plane)
    props, stages = propose_sequence(folder, detector, progress=progress)
    folder.write_det(props)
    return props, stages
