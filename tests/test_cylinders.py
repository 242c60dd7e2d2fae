"""Cylinders: the matching rule, frames crossed, the robust fit, cylinders.json/.csv and the ratios."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from slicetrack.datasets.cylinders_file import (CSV_HEADER, CylinderFileError, read_cylinders, read_cylinders_csv,
                                                read_cylinders_json, read_truth_cylinders, write_cylinders_csv,
                                                write_cylinders_json)
from slicetrack.errors import ParameterError, SlicetrackError
from slicetrack.evaluation.cylinders import evaluate_cylinders, evaluate_files, format_report
from slicetrack.geometry.cylinder_fit import CylinderFitParams, circle_along, circle_fit_2d, fit_cylinder
from slicetrack.geometry.cylinders import (Cylinder, admissible_matrix, crosses_frames, crossing_extent,
                                           cylinders_match, match_cylinders)
from slicetrack.geometry.sampling import cylinder_surface, orthonormal_frame


def cyl(p0, p1, r, id=1, **kw) -> Cylinder:
    return Cylinder(id=id, p0=np.asarray(p0, float), p1=np.asarray(p1, float), radius=r, **kw)


def rotated(truth: Cylinder, deg: float) -> Cylinder:
    """The truth turned by ``deg`` degrees about its mid-point (around y)."""
    t = math.radians(deg)
    half = truth.length / 2 * np.array([math.sin(t), 0.0, math.cos(t)])
    return cyl(truth.midpoint - half, truth.midpoint + half, truth.radius, id=99)


TRUTH = cyl([0, 0, 0], [0, 0, 2], 0.1)          # radius tolerance 0.015, offset tolerance 0.05


# ---------------------------------------------------------------------- matching rule
@pytest.mark.parametrize("deg, expected", [(0.0, True), (4.9, True), (5.1, False), (30.0, False)])
def test_axis_angle_limit_is_five_degrees(deg, expected):
    assert cylinders_match(rotated(TRUTH, deg), TRUTH) is expected


@pytest.mark.parametrize("truth_r, det_r, expected", [
    (0.1, 0.114, True), (0.1, 0.086, True), (0.1, 0.116, False), (0.1, 0.084, False),   # 15 % of 0.1
    (0.03, 0.039, True), (0.03, 0.021, True), (0.03, 0.041, False),                      # floor 0.01 m
])
def test_radius_tolerance_is_15_percent_with_a_1_cm_floor(truth_r, det_r, expected):
    truth = cyl([0, 0, 0], [0, 0, 2], truth_r)
    assert cylinders_match(cyl([0, 0, 0], [0, 0, 2], det_r), truth) is expected


@pytest.mark.parametrize("truth_r, shift, expected", [
    (0.1, 0.049, True), (0.1, 0.051, False),       # r / 2 = 0.05
    (0.02, 0.029, True), (0.02, 0.031, False),     # floor 0.03 m
])
def test_midpoint_offset_from_the_truth_axis_line(truth_r, shift, expected):
    truth = cyl([0, 0, 0], [0, 0, 2], truth_r)
    d = np.array([shift / math.sqrt(2), shift / math.sqrt(2), 0.0])
    assert cylinders_match(cyl(d, d + [0, 0, 2], truth_r), truth) is expected


def test_offset_is_measured_to_the_line_not_the_segment():
    # shifted along the axis and sideways by 0.04: the line distance is 0.04, overlap 1.4/2.6 >= 0.5
    truth = cyl([0, 0, 0], [0, 0, 2], 0.1)
    assert cylinders_match(cyl([0.04, 0, 0.6], [0.04, 0, 2.6], 0.1), truth)


@pytest.mark.parametrize("start, stop, expected", [
    (0.66, 2.66, True), (0.67, 2.67, False),       # overlap (2 - a) / (2 + a) around 1/2
    (0.0, 1.01, True), (0.0, 0.99, False),         # a shorter detection inside the truth
    (-0.9, 2.9, True), (-1.1, 3.1, False),         # a longer one: 2 / 3.8 and 2 / 4.2
])
def test_overlap_along_the_truth_axis_is_half_the_union(start, stop, expected):
    truth = cyl([0, 0, 0], [0, 0, 2], 0.1)
    assert cylinders_match(cyl([0, 0, start], [0, 0, stop], 0.1), truth) is expected


def test_reversed_axis_direction_matches():
    det = cyl([0.01, 0, 2.02], [0.01, 0, 0.02], 0.105)
    assert cylinders_match(det, TRUTH)
    assert match_cylinders([det], [TRUTH]) == [(0, 0)]


def test_one_to_one_the_closer_of_two_detections_wins():
    far = cyl([0.04, 0, 0], [0.04, 0, 2], 0.11, id=1)
    near = cyl([0.005, 0, 0], [0.005, 0, 2], 0.1, id=2)
    assert cylinders_match(far, TRUTH) and cylinders_match(near, TRUTH)
    assert match_cylinders([far, near], [TRUTH]) == [(1, 0)]


def test_one_to_one_maximises_the_number_of_matches():
    t1 = cyl([0, 0, 0], [0, 0, 2], 0.1, id=1)
    t2 = cyl([0.06, 0, 0], [0.06, 0, 2], 0.1, id=2)
    a = cyl([0.02, 0, 0], [0.02, 0, 2], 0.1, id=10)     # fits both, closer to t1
    b = cyl([-0.02, 0, 0], [-0.02, 0, 2], 0.1, id=11)   # fits t1 only
    assert admissible_matrix([a, b], [t1, t2]).tolist() == [[True, True], [True, False]]
    assert match_cylinders([a, b], [t1, t2]) == [(0, 1), (1, 0)]


def test_matching_many_is_a_maximum_one_to_one_matching_of_admissible_pairs():
    rng = np.random.default_rng(5)
    truth = []
    for k in range(150):
        p0 = rng.uniform(0, 5, 3)
        d = rng.normal(size=3)
        truth.append(cyl(p0, p0 + d / np.linalg.norm(d) * rng.uniform(0.5, 3), rng.uniform(0.02, 0.3), id=k + 1))
    det = []
    for k, t in enumerate(truth * 2):        # two noisy copies of each truth: half must be left over
        jitter = rng.normal(0, 0.01, (2, 3))
        det.append(cyl(t.p0 + jitter[0], t.p1 + jitter[1], t.radius * rng.uniform(0.9, 1.1), id=1000 + k))
    pairs = match_cylinders(det, truth)
    ok = admissible_matrix(det, truth)
    assert all(ok[i, j] for i, j in pairs)
    assert len({i for i, _ in pairs}) == len({j for _, j in pairs}) == len(pairs)
    best = maximum_bipartite_matching(csr_matrix(ok.astype(np.int8)), perm_type="column")
    assert len(pairs) == int((best >= 0).sum())
    # the brute force one-pair rule agrees with the vectorised matrix on a sample of pairs
    for i, j in rng.integers(0, [len(det), len(truth)], (200, 2)):
        assert cylinders_match(det[i], truth[j]) == ok[i, j]


def test_empty_inputs_match_nothing():
    assert match_cylinders([], [TRUTH]) == [] and match_cylinders([TRUTH], []) == []
    assert admissible_matrix([], [TRUTH]).shape == (0, 1)


# ---------------------------------------------------------------------- cylinder object
def test_cylinder_properties_and_json_round_trip():
    c = cyl([1, 2, 3], [1, 2, 7], 0.25, id=7, orientation="invariant", n_points=120, score=0.8)
    assert c.length == 4.0 and c.axis.tolist() == [0, 0, 1] and c.midpoint.tolist() == [1, 2, 5]
    assert Cylinder.from_json(json.loads(json.dumps(c.to_json()))) == c
    with pytest.raises(ParameterError, match="radius"):
        cyl([0, 0, 0], [0, 0, 1], -0.1)
    with pytest.raises(ParameterError, match="p0 == p1"):
        cyl([0, 0, 1], [0, 0, 1], 0.1)
    with pytest.raises(ParameterError, match="orientation"):
        cyl([0, 0, 0], [0, 0, 1], 0.1, orientation="sideways")


# ---------------------------------------------------------------------- frames crossed
def test_crossing_extent_of_vertical_horizontal_and_tilted_cylinders():
    vertical = cyl([0, 0, 0], [0, 0, 1.0], 0.1)
    horizontal = cyl([0, 0, 0], [1.0, 0, 0], 0.1)
    assert crossing_extent(vertical, (0, 0, 1)) == pytest.approx(1.0)
    assert crossing_extent(horizontal, (0, 0, 1)) == pytest.approx(0.2)
    assert crossing_extent(horizontal, "x") == pytest.approx(1.0)
    tilted = cyl([0, 0, 0], [0.6, 0, 0.8], 0.1)            # L = 1, dz = 0.8
    assert crossing_extent(tilted, (0, 0, 5)) == pytest.approx(0.8 + 0.2 * 0.6)
    assert crosses_frames(vertical, [(0, 0, 1)], interval=0.1)
    assert not crosses_frames(horizontal, [(0, 0, 1)], interval=0.1)          # 0.2 m < 4 x 0.1 m
    assert crosses_frames(horizontal, [(0, 0, 1), (1, 0, 0)], interval=0.1)   # the best axis counts
    assert crosses_frames(cyl([0, 0, 0], [1, 0, 0], 0.2), "z", interval=0.1)   # exactly 4 intervals


# ---------------------------------------------------------------------- fits
def arc_points(rng, *, n=1500, radius=0.1, length=1.0, axis=(0.3, 0.2, 1.0), centre=(2.0, -1.0, 0.5),
               degrees=120.0, noise=0.01, outliers=0.1):
    """Points on a 120-degree arc of a cylinder: radius noise (fraction of r), uniform outliers."""
    e1, e2, w = orthonormal_frame(np.asarray(axis, float))
    th = rng.uniform(0, math.radians(degrees), n)
    t = rng.uniform(0, length, n)
    r = radius * (1 + noise * rng.normal(size=n))
    p = np.asarray(centre) + t[:, None] * w + r[:, None] * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    k = int(outliers * n)
    lo, hi = p.min(axis=0) - radius, p.max(axis=0) + radius
    p[:k] = rng.uniform(lo, hi, (k, 3))
    return p, w


@pytest.mark.parametrize("seed, radius, length", [(0, 0.1, 1.0), (1, 0.05, 0.6), (2, 0.4, 0.8), (3, 0.02, 2.0)])
def test_fit_of_a_partial_noisy_arc_with_outliers(seed, radius, length):
    rng = np.random.default_rng(seed)
    pts, w = arc_points(rng, radius=radius, length=length)
    fit = fit_cylinder(pts)
    assert fit.ok, fit.reason
    angle = math.degrees(math.acos(min(1.0, abs(float(fit.axis @ w)))))
    assert angle < 1.0
    assert fit.radius == pytest.approx(radius, rel=0.05)
    # most outliers (the first 10 %) are rejected, most surface points kept
    k = int(0.1 * len(pts))
    assert fit.inliers[k:].mean() > 0.95 and fit.inliers[:k].mean() < 0.3
    assert fit.n_inliers == int(fit.inliers.sum()) and fit.rms < 0.05 * radius
    c = fit.to_cylinder(5)
    assert c.n_points == fit.n_inliers and c.length >= 0.95 * length


def test_fit_with_an_initial_guess_and_huber_loss():
    rng = np.random.default_rng(4)
    pts, w = arc_points(rng, radius=0.15, length=1.5, centre=(1e5, 2e5, 30.0))     # UTM-like offsets
    fit = fit_cylinder(pts, axis=w + [0.05, 0, 0], radius=0.13, params=CylinderFitParams(loss="huber"))
    assert fit.ok, fit.reason
    assert math.degrees(math.acos(min(1.0, abs(float(fit.axis @ w))))) < 1.0
    assert fit.radius == pytest.approx(0.15, rel=0.05)


@pytest.mark.parametrize("name", ["three points", "collinear", "plane patch", "thin plane patch"])
def test_degenerate_inputs_are_returned_failures(name):
    rng = np.random.default_rng(7)
    if name == "three points":
        pts = rng.normal(size=(3, 3))
    elif name == "collinear":
        pts = np.outer(np.linspace(0, 1, 50), [1.0, 2.0, 3.0]) + [5, 5, 5]
    elif name == "plane patch":
        pts = np.column_stack([rng.uniform(0, 1, (400, 2)), np.zeros(400)])
    else:
        pts = np.column_stack([rng.uniform(0, 1, 400), rng.uniform(0, 0.4, 400), rng.normal(0, 1e-3, 400)])
    fit = fit_cylinder(pts)
    assert not fit.ok and fit.reason
    assert fit.inliers.shape == (len(pts),) and not fit.inliers.any()
    with pytest.raises(ParameterError):
        fit.to_cylinder(1)


def test_a_fit_running_off_on_a_plate_stops_early_and_fails_as_it_would_have():
    """A cylinder started on a flat plate (1 x 0.3 m, 3 mm noise) flattens out towards an ever larger
    radius: the round stops once the radius passes ``runaway_radius`` times the points' extent, and
    the fit fails as degenerate in fewer evaluations than it took to fail without the bound."""
    rng = np.random.default_rng(5)
    n = 800
    pts = np.column_stack([rng.uniform(0, 1.0, n), rng.uniform(-0.15, 0.15, n), rng.normal(0, 0.003, n)])
    start = dict(axis=(1, 0, 0), centre=(0.5, 0, -0.2), radius=0.2)
    bounded = fit_cylinder(pts, **start)
    free = fit_cylinder(pts, **start, params=CylinderFitParams(runaway_radius=0))
    assert not bounded.ok and "ran past 100 times the points' extent" in bounded.reason
    assert not free.ok and "degenerate" in free.reason and free.radius > 100 * 1.05
    assert bounded.nfev < free.nfev
    # a true cylinder's fit is the same either way
    arc, w = arc_points(np.random.default_rng(0), radius=0.1, length=1.0)
    a, b = fit_cylinder(arc), fit_cylinder(arc, params=CylinderFitParams(runaway_radius=0))
    assert a.ok and b.ok and a.radius == b.radius and np.array_equal(a.inliers, b.inliers)
    with pytest.raises(ParameterError, match="runaway-radius"):
        CylinderFitParams(runaway_radius=-1.0)


def test_bad_input_raises():
    with pytest.raises(ParameterError, match=r"\(n, 3\)"):
        fit_cylinder(np.zeros((10, 2)))
    with pytest.raises(ParameterError, match="finite"):
        fit_cylinder(np.full((20, 3), np.nan))
    with pytest.raises(ParameterError, match="loss"):
        CylinderFitParams(loss="l2")
    with pytest.raises(ParameterError, match="f-scale"):
        CylinderFitParams(f_scale=0.0)


def test_circle_along_is_the_cross_section_seen_along_the_axis():
    """A horizontal tank's side (r 0.9 m, a 90 degree arc, 3 % noise) seen along an axis a degree
    off its own gives its circle; a plate and too few points give none."""
    rng = np.random.default_rng(2)
    phi = rng.uniform(np.radians(-30), np.radians(60), 20000)
    x = rng.uniform(1.0, 3.0, 20000)
    pts = np.c_[x, 5.0 - 0.9 * np.cos(phi), 1.5 + 0.9 * np.sin(phi)] + rng.normal(0, 0.027, (20000, 3))
    centre, r = circle_along(pts, np.array([1.0, 0.017, 0.0]) * 3.0)      # not of unit length
    assert r == pytest.approx(0.9, rel=0.03)
    off = centre - np.array([0.0, 5.0, 1.5])
    assert np.hypot(off[1], off[2]) < 0.05 and 1.0 < centre[0] < 3.0       # on the axis, among the points
    plate = np.c_[rng.uniform(0, 2, 5000), rng.uniform(0, 1, 5000), rng.normal(0, 0.003, 5000)]
    assert circle_along(plate, (1.0, 0.0, 0.0)) is None
    assert circle_along(pts[:5], (1.0, 0.0, 0.0)) is None


def test_circle_fit_2d_recovers_an_arc_and_refuses_a_line():
    rng = np.random.default_rng(2)
    th = rng.uniform(0, math.pi / 2, 200)                 # a quarter arc: Kasa alone is biased small
    xy = np.column_stack([3 + 0.5 * np.cos(th), -1 + 0.5 * np.sin(th)]) + rng.normal(0, 0.005, (200, 2))
    cx, cy, r, rms = circle_fit_2d(xy)
    assert (cx, cy, r) == pytest.approx((3, -1, 0.5), abs=0.01)
    assert rms == pytest.approx(0.005, rel=0.3)      # the radial part of the noise
    assert all(math.isnan(v) for v in circle_fit_2d(np.column_stack([np.arange(10.0), 2 * np.arange(10.0)])))
    assert all(math.isnan(v) for v in circle_fit_2d(np.zeros((2, 2))))


# ---------------------------------------------------------------------- files
ROWS = [cyl([0.1, 0.2, 0.3], [0.1 + 0.2, 1e5 + 0.1, 3.0], 0.1 + 0.2, id=1, orientation="invariant", n_points=17,
            score=0.123456789012345),
        cyl([1, 2, 3], [4, 5, 6], 0.05, id=2, orientation="", n_points=0, score=1.0)]


def test_cylinders_json_round_trip_keeps_values_and_extra_keys(tmp_path):
    path = tmp_path / "cylinders.json"
    rows = [c.to_json() for c in ROWS]
    rows[1]["kind"] = "pipe"
    write_cylinders_json(path, rows, meta={"source": {"path": "cloud.ply"}, "units": "m"})
    back, meta = read_cylinders_json(path)
    assert meta == {"source": {"path": "cloud.ply"}, "units": "m"}
    assert back == rows
    assert [Cylinder.from_json(r) for r in back] == ROWS
    write_cylinders_json(path, ROWS)                      # Cylinder objects are accepted too
    assert read_cylinders(tmp_path) == [c.to_json() for c in ROWS]


def test_cylinders_csv_round_trip_keeps_values(tmp_path):
    path = write_cylinders_csv(tmp_path / "cylinders.csv", ROWS)
    assert path.read_text().splitlines()[0] == ",".join(CSV_HEADER)
    assert [Cylinder.from_json(r) for r in read_cylinders_csv(path)] == ROWS


@pytest.mark.parametrize("doc, what", [
    ([1, 2], "expected an object"),
    ({"tracks": []}, "no \"cylinders\" key"),
    ({"cylinders": {"id": 1}}, "expected a list"),
    ({"cylinders": [{"id": 1, "p0": [0, 0, 0], "p1": [0, 0, 1]}]}, "missing radius"),
    ({"cylinders": [{"id": 1, "p0": [0, 0], "p1": [0, 0, 1], "radius": 0.1}]}, "p0"),
    ({"cylinders": [{"id": 1, "p0": [0, 0, 0], "p1": [0, 0, 1], "radius": -0.1}]}, "radius"),
    ({"cylinders": [{"id": 1, "p0": [0, 0, 0], "p1": [0, 0, 1], "radius": 0.1, "orientation": "up"}]},
     "orientation"),
    ({"cylinders": [{"id": 1, "p0": [0, 0, 0], "p1": [0, 0, 1], "radius": 0.1}] * 2}, "appears twice"),
])
def test_bad_cylinders_json_raises_one_line_naming_the_file(tmp_path, doc, what):
    path = tmp_path / "cylinders.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(SlicetrackError) as info:
        read_cylinders_json(path)
    assert isinstance(info.value, CylinderFileError)
    message = str(info.value)
    assert str(path) in message and what in message and "\n" not in message


def test_bad_files_raise_with_the_path(tmp_path):
    bad_json = tmp_path / "broken.json"
    bad_json.write_text("{\"cylinders\": [")
    with pytest.raises(CylinderFileError, match="not valid JSON") as info:
        read_truth_cylinders(bad_json)
    assert str(bad_json) in str(info.value)
    csv_path = tmp_path / "cylinders.csv"
    csv_path.write_text("id,x,y\n1,2,3\n")
    with pytest.raises(CylinderFileError, match="header"):
        read_cylinders_csv(csv_path)
    csv_path.write_text(",".join(CSV_HEADER) + "\n1,0,0,0,0,0,1,abc,,0,1\n")
    with pytest.raises(CylinderFileError, match=r"cylinders\.csv:2: radius 'abc' is not a number"):
        read_cylinders_csv(csv_path)
    with pytest.raises(CylinderFileError, match="no such file"):
        read_cylinders(tmp_path / "absent.json")
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"cylinders": [{"id": 0, "kind": "pipe", "p0": [0, 0, 0], "p1": [1, 0, 0],
                                                "radius": 0.1}], "distractors": []}))
    with pytest.raises(CylinderFileError, match="id 0 must be >= 1"):
        read_truth_cylinders(scene)


def test_truth_from_a_scene_json(tmp_path):
    doc = {"format": 1, "units": "m", "distractors": [{"kind": "elbow"}],
           "cylinders": [{"id": 3, "kind": "pipe", "p0": [0, 0, 0], "p1": [2, 0, 0], "radius": 0.05, "length": 2.0,
                          "holes": 1},
                         {"id": 4, "kind": "column", "p0": [5, 5, 0], "p1": [5, 5, 6], "radius": 0.4}]}
    (tmp_path / "scene.json").write_text(json.dumps(doc))
    rows = read_truth_cylinders(tmp_path)
    assert [r["id"] for r in rows] == [3, 4] and rows[0]["kind"] == "pipe"
    assert all(r["orientation"] == "" and r["n_points"] == 0 and r["score"] == 1.0 for r in rows)
    truth = [Cylinder.from_json(r) for r in rows]
    assert truth[1].length == 6.0 and truth[0].radius == 0.05


# ---------------------------------------------------------------------- evaluation
def _scene():
    truth = [cyl([k, 0, 0], [k, 0, 3], 0.1, id=k + 1) for k in range(4)]          # vertical: count
    truth.append(cyl([0, 5, 1], [0.3, 5, 1], 0.02, id=9))                          # 0.04 m across: does not
    detected = [cyl(t.p0 + [0.01, 0, 0], t.p1 + [0.01, 0, 0.05], 0.1, id=100 + k) for k, t in enumerate(truth[:3])]
    detected.append(cyl([0, 5, 1], [0.28, 5, 1], 0.021, id=200))                   # finds the small one
    detected.append(cyl([10, 10, 0], [10, 10, 2], 0.2, id=300))                    # false, vertical
    detected.append(cyl([20, 0, 1], [22, 0, 1], 0.05, id=301))                     # false, horizontal
    return detected, truth


def test_ratios_strict_and_all_on_a_hand_made_case():
    detected, truth = _scene()
    ev = evaluate_cylinders(detected, truth, slicing_axes=[(0, 0, 1)], interval=0.1, min_frames=4)
    s, a = ev.strict.total, ev.all.total
    assert (s.n_truth, s.n_recognised, s.n_false) == (4, 3, 2)
    assert (s.recall, s.error, s.precision) == pytest.approx((0.75, 0.5, 0.6))
    assert (a.n_truth, a.n_recognised, a.n_false) == (5, 4, 2)
    assert (a.recall, a.error, a.precision) == pytest.approx((0.8, 0.4, 4 / 6))
    assert ev.missed_strict == (4,) and ev.missed == (4,)
    assert ev.false_ids == (300, 301) and ev.ignored_ids == (200,) and ev.not_counted == (9,)
    assert set(ev.matches) == {(100, 1), (101, 2), (102, 3), (200, 9)}
    inv, var = ev.strict.by_orientation["invariant"], ev.strict.by_orientation["variant"]
    assert (inv.n_truth, inv.n_recognised, inv.n_false) == (4, 3, 1)
    assert (var.n_truth, var.n_recognised, var.n_false) == (0, 0, 1) and math.isnan(var.recall)
    assert ev.all.by_orientation["variant"].n_truth == 1
    bands = ev.all.by_radius
    assert bands["<0.03"].n_truth == 1 and bands["<0.03"].n_recognised == 1
    assert bands["0.03-0.1"].n_false == 1 and bands["0.1-0.3"].n_truth == 4 and bands["0.1-0.3"].n_false == 1
    # the small horizontal one counts once it is sliced along x as well
    ev_x = evaluate_cylinders(detected, truth, slicing_axes=["z", "x"])
    assert ev_x.strict.total.n_truth == 4                # 0.3 m along x: still under 4 x 0.1 m
    assert evaluate_cylinders(detected, truth, slicing_axes=["z", "x"], interval=0.05,
                              min_frames=4).strict.total.n_truth == 5
    report = format_report(ev)
    assert "strict" in report and "0.750" in report and "300, 301" in report and "ignored in strict" in report
    json.dumps(ev.as_dict())


def test_evaluate_files_agrees_with_the_objects(tmp_path):
    detected, truth = _scene()
    out = tmp_path / "out"
    write_cylinders_json(out / "cylinders.json", detected, meta={"units": "m"})
    write_cylinders_json(tmp_path / "truth.json", truth)
    ev = evaluate_files(out, tmp_path / "truth.json", interval=0.1)
    assert ev == evaluate_cylinders(detected, truth)
    write_cylinders_csv(out / "dets.csv", detected)
    assert evaluate_files(out / "dets.csv", tmp_path / "truth.json").strict.total.n_recognised == 3


def test_evaluation_rejects_bad_options():
    detected, truth = _scene()
    with pytest.raises(ParameterError, match="interval"):
        evaluate_cylinders(detected, truth, interval=0)
    with pytest.raises(ParameterError, match="slicing axis"):
        evaluate_cylinders(detected, truth, slicing_axes=["w"])
    assert evaluate_cylinders([], truth).strict.total.recall == 0.0
    assert math.isnan(evaluate_cylinders(detected, []).all.total.recall)


def test_perpendicular_basis_is_orthonormal_for_one_axis_or_many():
    from slicetrack.geometry.cylinders import perpendicular_basis

    rng = np.random.default_rng(3)
    d = rng.normal(size=(50, 3))
    d = np.vstack([d, [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0]]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    e1, e2 = perpendicular_basis(d)
    for a, b in ((d, e1), (d, e2), (e1, e2)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(e1, axis=1), 1)
    np.testing.assert_allclose(np.linalg.norm(e2, axis=1), 1)
    one1, one2 = perpendicular_basis(d[7])
    assert one1.shape == (3,) and np.allclose(one1, e1[7]) and np.allclose(one2, e2[7])


@pytest.mark.parametrize("n", [500, 30000])             # under and over params.max_points
def test_fitting_with_overwrite_points_gives_the_same_fit_with_one_copy_fewer(n):
    """``overwrite_points``: the fit centres a writable float64 array in place instead of copying it,
    and gives the same cylinder, bit for bit; other inputs are left as they were."""
    rng = np.random.default_rng(4)
    pts = cylinder_surface((0.2, 0.1, -0.3), (1.5, -0.5, 2.0), 0.15, n, rng)
    pts += rng.normal(0, 0.002, pts.shape)
    pts = np.r_[pts, rng.uniform(-1, 2, (n // 10, 3))]           # outliers
    start = dict(axis=(1.3, -0.6, 2.3), centre=(0.2, 0.1, -0.3), radius=0.12)
    for kw in ({}, start):
        ref = fit_cylinder(pts.copy(), **kw)
        mine = pts.copy()
        got = fit_cylinder(mine, overwrite_points=True, **kw)
        assert ref.ok and got.ok
        for name in ("p0", "p1", "radius", "rms", "n_inliers", "nfev"):
            assert np.array_equal(getattr(ref, name), getattr(got, name)), name
        np.testing.assert_array_equal(ref.inliers, got.inliers)
        assert not np.array_equal(mine, pts)                     # centred in place
        np.testing.assert_allclose(mine.mean(axis=0), 0, atol=1e-12)
    single = pts.astype(np.float32)
    before = single.copy()
    assert fit_cylinder(single, overwrite_points=True).ok        # a float32 array is converted, not written
    np.testing.assert_array_equal(single, before)
    strided = np.asfortranarray(pts)
    fit_cylinder(strided, overwrite_points=True)
    np.testing.assert_array_equal(strided, pts)
