"""The proposal stage scores several slices at once on threads and keeps only the scores a decision
reads; the proposals must not depend on either."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.cli import main
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.detection.pipeline import DetectParams
from slicetrack.detection.proposals import propose_sequence, sequence_detector
from slicetrack.errors import ParameterError


@pytest.fixture(scope="module")
def demo_slices(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--slice-only", "-q", "-o", str(out)]) == 0
    return SequenceFolder(out / "seq-z")


def test_proposals_on_two_threads_are_the_proposals_on_one(demo_slices):
    folder = demo_slices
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
    with pytest.raises(ParameterError, match="plane box"):
        DetectParams(plane_box=-0.5)


def test_compact_scores_decide_as_all_scores(demo_slices):
    det, _ = sequence_detector(demo_slices, None)
    seen = 0
    for f in range(1, demo_slices.frames + 1, 3):
        img = demo_slices.read_image(f)
        full = det.score_windows(img)
        small = det.score_windows(img, compact=True)
        assert len(small["windows"]) <= len(full["windows"])
        # the windows kept, in the order of all of them (scored tile by tile, put back in order)
        kept = ~np.isnan(full["ferns"])
        np.testing.assert_array_equal(small["windows"], full["windows"][kept])
        for k in ("root", "parts", "ferns", "verifier", "variant"):
            np.testing.assert_array_equal(small[k], full[k][kept])
        seen += len(full["windows"]) - len(small["windows"])
        for floor in (None, 0.0):
            a, b = det.decide(full, ferns_floor=floor), det.decide(small, ferns_floor=floor)
            assert a.stages == b.stages and a.orientation == b.orientation
            np.testing.assert_array_equal(a.boxes, b.boxes)
            np.testing.assert_array_equal(a.scores, b.scores)
    assert seen > 1000                                      # the compact scores did drop windows
    with pytest.raises(ParameterError, match="compact"):
        det.score_windows(img, compact=True, keep_all=True)


def test_slices_are_scored_with_blas_on_one_thread_and_the_limit_is_lifted_after(demo_slices):
    # idle BLAS threads spin for work and took the cores from the scoring threads
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads() -> list[int]:
        return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]

    det, _ = sequence_detector(demo_slices, None)
    seen = []
    score = det.detect_with_scores

    def spy(*args, **kwargs):
        seen.append(blas_threads())
        return score(*args, **kwargs)

    det.detect_with_scores = spy
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()
        props, _ = propose_sequence(demo_slices, det, frames=[1, 2, 3], workers=2)
        after = blas_threads()
    assert before and set(before) == {2} and after == before
    assert len(seen) == 3 and all(set(s) == {1} for s in seen)
    ref, _ = propose_sequence(demo_slices, sequence_detector(demo_slices, None)[0], frames=[1, 2, 3], workers=1)
    np.testing.assert_array_equal(props.scores, ref.scores)
