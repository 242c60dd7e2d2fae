"""Proposals of a whole sequence: ``slicetrack proposals SEQ [--model MODEL]``.

Writes ``SEQ/det/det.txt`` and ``SEQ/det/proposals.csv`` (the same rows in the same order, the
second with orientation labels). The model is the one shipped in the package unless one is named;
a sequence rendered at another pixel size or grey mapping than the model's is refused.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import resources
from pathlib import Path

import numpy as np

from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.datasets.sidecars import Proposals
from slicetrack.detection.cascade import CascadeDetector, Detections
from slicetrack.detection.detector_files import check_rendering, load_detector
from slicetrack.errors import ModelError, SequenceError
from slicetrack.slicing.mapping import SliceMapping

__all__ = ["default_model_dir", "sequence_detector", "propose_sequence", "write_proposals"]


def default_model_dir() -> Path:
    """The model shipped in the package (``slicetrack/models/default``)."""
    path = Path(str(resources.files("slicetrack") / "models" / "default"))
    if not (path / "model.json").exists():
        raise ModelError(f"{path}: the shipped model is missing from this installation")
    return path


def sequence_detector(folder: SequenceFolder, model: str | Path | None = None) -> tuple[CascadeDetector, dict]:
    """The detector of ``model`` (the shipped one when None), checked against the sequence's rendering."""
    model_dir = Path(model) if model is not None else default_model_dir()
    detector, doc = load_detector(model_dir)
    mapping = SliceMapping.from_json(folder.slices_json(), where=str(folder.path / "slices.json"))
    check_rendering(doc, pixel=mapping.pixel, render=mapping.render.to_json(), where=str(folder.path))
    return detector, doc


def propose_sequence(folder: SequenceFolder, detector: CascadeDetector, *, ferns_floor: float | None = None,
                     frames: list[int] | None = None,
                     progress: Callable[[str, int, int], None] | None = None) -> tuple[Proposals, dict]:
    """Run the detector on every frame.

    Returns
    -------
    proposals : Proposals
        Rows by frame, best score first within a frame.
    stages : dict of str to int
        Windows entering each cascade stage, summed over the frames.
    """
    frames = list(range(1, folder.frames + 1)) if frames is None else frames
    fr, bx, sc, orient, stages = [], [], [], [], {}
    for k, f in enumerate(frames):
        det: Detections = detector.detect(folder.read_image(f), ferns_floor=ferns_floor)
        order = np.argsort(-det.scores, kind="stable")
        fr.append(np.full(len(order), f, np.int64))
        bx.append(det.boxes[order])
        sc.append(det.scores[order])
        orient += [det.orientation[i] for i in order]
        for key, v in det.stages.items():
            stages[key] = stages.get(key, 0) + v
        if progress:
            progress("proposals", k + 1, len(frames))
    if not frames:
        raise SequenceError(f"{folder.path}: no frames")
    props = Proposals(np.concatenate(fr), np.concatenate(bx).reshape(-1, 4), np.concatenate(sc), tuple(orient))
    return props, stages


def write_proposals(seq: str | Path, *, model: str | Path | None = None,
                    progress: Callable[[str, int, int], None] | None = None) -> tuple[Proposals, dict]:
    """Detect on every frame of ``seq`` and write its ``det/`` files."""
    folder = SequenceFolder(seq)
    missing = folder.check_images()
    if missing:
        raise SequenceError(f"{folder.path}: {len(missing)} of {folder.frames} images missing "
                            f"(first: frame {missing[0]})")
    detector, _ = sequence_detector(folder, model)
    props, stages = propose_sequence(folder, detector, progress=progress)
    folder.write_det(props)
    return props, stages
