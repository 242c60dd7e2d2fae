"""The memory gate lets work start beside other work only while the estimates fit its budget, and
the proposals through it are the proposals without it."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from slicetrack.cli import main
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.detection.memory_gate import MemoryGate, region_working_set, strip_working_set
from slicetrack.detection.pipeline import DetectParams
from slicetrack.detection.proposals import propose_sequence, sequence_detector
from slicetrack.errors import ParameterError


class _Recorded(MemoryGate):
    """A gate that keeps every cost asked of it, and (in ``made``) every gate of its kind made."""

    made: list["_Recorded"] = []

    def __init__(self, budget=None):
        super().__init__(budget)
        self.costs: list[float] = []
        _Recorded.made.append(self)

    def hold(self, cost):
        self.costs.append(float(cost))
        return super().hold(cost)


def _run_two(gate: MemoryGate, costs: tuple[float, float]) -> list[str]:
    """Two threads hold ``costs``; the first holds until the second has tried. The events in order."""
    events: list[str] = []
    lock = threading.Lock()
    first_in = threading.Event()
    second_tried = threading.Event()

    def log(s: str) -> None:
        with lock:
            events.append(s)

    def first() -> None:
        with gate.hold(costs[0]):
            log("a in")
            first_in.set()
            second_tried.wait(5)
            time.sleep(0.2)                     # the second, if it waits, is still waiting now
            log("a out")

    def second() -> None:
        first_in.wait(5)
        second_tried.set()
        with gate.hold(costs[1]):
            log("b in")

    ts = [threading.Thread(target=first), threading.Thread(target=second)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(10)
    return events


def test_a_holder_waits_while_it_would_not_fit_beside_another():
    gate = MemoryGate(100.0)
    assert _run_two(gate, (70.0, 50.0)) == ["a in", "a out", "b in"]
    assert gate.waited == 1 and gate.peak == 70.0 and gate._held == 0 and gate._running == 0


def test_holders_that_fit_run_side_by_side():
    gate = MemoryGate(100.0)
    assert _run_two(gate, (40.0, 50.0)) == ["a in", "b in", "a out"]
    assert gate.waited == 0 and gate.peak == 90.0


def test_no_budget_never_waits_and_one_always_runs():
    gate = MemoryGate(None)
    assert _run_two(gate, (1e12, 1e12)) == ["a in", "b in", "a out"]
    alone = MemoryGate(10.0)
    with alone.hold(1e9):                       # over the budget, but nothing else runs
        assert alone._running == 1
    assert alone.waited == 0 and alone._held == 0


def test_a_holder_that_fails_gives_its_share_back():
    gate = MemoryGate(100.0)
    with pytest.raises(RuntimeError):
        with gate.hold(80.0):
            raise RuntimeError("boom")
    assert gate._held == 0 and gate._running == 0
    assert _run_two(gate, (80.0, 10.0)) == ["a in", "b in", "a out"]


@pytest.mark.parametrize("budget", [0, -1.0])
def test_bad_budgets_are_refused(budget):
    with pytest.raises(ParameterError, match="must be positive"):
        MemoryGate(budget)
    with pytest.raises(ParameterError, match="proposal memory"):
        DetectParams(proposal_memory=budget)


def test_the_working_set_grows_with_the_crop_and_the_windows():
    small = region_working_set((100, 100), 10)
    assert region_working_set((1000, 1000), 10) > small
    assert region_working_set((100, 100), 100_000) > small
    # measured on medium plant 12 at 3 % noise (resident set, heap given back before): its rack
    # region of 1902 x 1532 pixels and 1.17 M windows held 135 MB, one of 1902 x 1279 and 174 000
    # windows 91 MB, the floor's region (2.5 M windows) 146 MB; the estimate is within a fifth
    for shape, windows, held in (((1532, 1902), 1_167_841, 135.4e6), ((1279, 1902), 173_514, 91.2e6),
                                 ((1532, 1902), 2_524_894, 146.3e6)):
        assert 0.85 * held < region_working_set(shape, windows) < 1.2 * held


def test_the_strip_stage_estimate_grows_with_the_slice_and_its_occupied_pixels():
    # measured there too: 40-58 MB on slices of 1532 x 1902 pixels with 4 500-87 000 occupied, 127 MB
    # on the floor's slice (962 000 occupied); the estimate errs on the side of holding more
    for occupied, held in ((4_498, 57.7e6), (87_113, 57.5e6), (962_016, 126.8e6)):
        assert 0.95 * held < strip_working_set((1532, 1902), occupied) < 1.5 * held
    assert strip_working_set((1532, 1902), 10) < strip_working_set((3000, 3000), 10)


@pytest.fixture(scope="module")
def demo_slices(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--slice-only", "-q", "-o", str(out)]) == 0
    return SequenceFolder(out / "seq-z")


def test_proposals_under_a_tight_budget_are_the_proposals_without_one(demo_slices, monkeypatch):
    import slicetrack.detection.proposals as proposals

    gates = _Recorded.made = []
    monkeypatch.setattr(proposals, "MemoryGate", _Recorded)
    det, _ = sequence_detector(demo_slices, None)
    frames = list(range(1, 13))
    a, sa = propose_sequence(demo_slices, det, frames=frames, workers=2)
    # a budget below any region's estimate: every region runs alone
    b, sb = propose_sequence(demo_slices, det, frames=frames, workers=2, memory=1.0)
    assert gates[0].budget is None and gates[0].waited == 0 and gates[0].peak > 0
    assert gates[1].budget == 1.0 and gates[1].waited > 0       # regions did wait for each other
    assert len(a.frame) > 20 and sa == sb and a.orientation == b.orientation
    for x, y in ((a.frame, b.frame), (a.boxes, b.boxes), (a.scores, b.scores)):
        np.testing.assert_array_equal(x, y)


def test_the_strip_stage_holds_the_gate_for_its_estimate(demo_slices):
    det, _ = sequence_detector(demo_slices, None)
    assert det.strips is not None
    image = demo_slices.read_image(6)
    gate = _Recorded()
    with_gate, _ = det.detect_with_scores(image, compact=True, gate=gate)
    want = strip_working_set(image.shape, int(np.count_nonzero(image)))
    # the regions' holds, then the strip stage's, after them (decide runs once the regions are scored)
    assert len(gate.costs) >= 2 and gate.costs[-1] == pytest.approx(want)
    alone = det.detect(image)
    np.testing.assert_array_equal(with_gate.boxes, alone.boxes)
    np.testing.assert_array_equal(with_gate.scores, alone.scores)
