"""The proposal stage scores several slices at once on threads; the result must not depend on it."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.cli import main
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.detection.pipeline import DetectParams
from slicetrack.detection.proposals import propose_sequence, sequence_detector
from slicetrack.errors import ParameterError


def test_proposals_on_two_threads_are_the_proposals_on_one(tmp_path):
    assert main(["demo", "--slice-only", "-q", "-o", str(tmp_path)]) == 0
    folder = SequenceFolder(tmp_path / "seq-z")
    det, _ = sequence_detector(folder, None)
    frames = list(range(1, 13))
    a, sa = propose_sequence(folder, det, frames=frames, workers=1)
    b, sb = propose_sequence(folder, det, frames=frames, workers=2)
    assert len(a.frame) > 20 and sa == sb and a.orientation == b.orientation
    for x, y in ((a.frame, b.frame), (a.boxes, b.boxes), (a.scores, b.scores)):
        np.testing.assert_array_equal(x, y)
    assert list(a.frame) == sorted(a.frame)                       # in frame order
    with pytest.raises(ParameterError, match="workers 0"):
        propose_sequence(folder, det, frames=frames, workers=0)
    with pytest.raises(ParameterError, match="workers 0"):
        DetectParams(workers=0)
