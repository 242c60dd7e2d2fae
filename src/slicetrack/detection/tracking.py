"""Tracking a whole sequence folder: its proposals through the MDP tracker into ``SEQ/results/``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.datasets.sidecars import Proposals
from slicetrack.detection.mdp import MDPTracker, TrackerModel, TrackingResult, write_results
from slicetrack.detection.proposals import default_model_dir
from slicetrack.detection.tracker_files import load_tracker
from slicetrack.errors import SequenceError

__all__ = ["sequence_tracker", "track_sequence"]


def sequence_tracker(model: str | Path | None = None) -> tuple[TrackerModel, dict]:
    """The tracker of ``model`` (the shipped one when None)."""
    return load_tracker(Path(model) if model is not None else default_model_dir())


def track_sequence(folder: SequenceFolder, model: TrackerModel, *, proposals: Proposals | None = None,
                   write: bool = True, progress: Callable[[str, int, int], None] | None = None) -> TrackingResult:
    """Run the tracker over a sequence (its ``det/`` proposals unless given) and write ``results/``."""
    if proposals is None:
        if not (folder.path / "det" / "proposals.csv").exists():
            raise SequenceError(f"{folder.path / 'det' / 'proposals.csv'}: no proposals to track "
                                "(run slicetrack proposals first)")
        proposals = folder.read_proposals()
    result = MDPTracker(model).track(folder.read_image, folder.frames, proposals, progress=progress)
    if write:
        write_results(folder, result)
    return result
