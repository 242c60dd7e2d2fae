"""``slicetrack detect`` end to end on a small synthetic plant, its output folder against the
contract, ``evaluate cylinders`` / ``evaluate tracks``, and one-line errors on bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from slicetrack.cli import main
from slicetrack.datasets.cylinders_file import read_cylinders_csv, read_cylinders_json, read_truth_cylinders
from slicetrack.datasets.clouds import read_cloud
from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.evaluation.cylinders import evaluate_cylinders
from slicetrack.geometry.cylinders import Cylinder

#: Strict recall (truth crossing >= 4 frames) and precision the shipped model reaches on this plant
#: with z slices: the issue's regression guard of 0.8 (measured 0.818, 9 of the 11 strict cylinders,
#: at precision 1.000; the two missed are a 2 cm pipe and a 45-degree one, 127 and 63 points in the
#: cloud). Small plants vary: seeds 1-8 give 0.33-0.82, mostly for strict cylinders the scanners
#: barely saw (up to 3 with no point at all).
RECALL_GUARD = 0.8
PRECISION_GUARD = 0.8


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "slicetrack.cli", *args], capture_output=True, text=True,
                          timeout=900)


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("detect")
    assert main(["synth", "scene", "--preset", "small", "--seed", "21", "-o", str(d / "scene"), "-q"]) == 0
    p = run("detect", str(d / "scene" / "cloud.ply"), "-o", str(d / "out"), "-q")
    assert p.returncode == 0, p.stderr
    assert "cylinders from" in p.stdout and "s per 1e5 points" in p.stdout
    return d


def test_the_output_folder_follows_the_contract(out):
    o = out / "out"
    for name in ("cylinders.json", "cylinders.csv", "labels.ply", "cylinders.obj", "report.png", "run.json"):
        assert (o / name).is_file(), name
    rows, meta = read_cylinders_json(o / "cylinders.json")
    assert len(rows) > 3 and meta["units"] == "m" and meta["source"]["points"] > 500_000
    csv_rows = read_cylinders_csv(o / "cylinders.csv")
    assert [r["id"] for r in csv_rows] == [r["id"] for r in rows]
    assert np.allclose([r["radius"] for r in csv_rows], [r["radius"] for r in rows])
    cyl = [Cylinder.from_json(r) for r in rows]
    assert [c.id for c in cyl] == list(range(1, len(cyl) + 1))
    assert all(c.orientation in ("invariant", "variant") and c.n_points > 0 and c.radius > 0 for c in cyl)
    run_doc = json.loads((o / "run.json").read_text())
    assert {"read", "slice z", "proposals z", "tracking z", "recovery z", "total"} <= set(run_doc["timings_s"])
    assert run_doc["input"]["hash"].startswith("blake2b:") and run_doc["cylinders"] == len(cyl)
    assert run_doc["parameters"]["plane_box"] == 1.5          # no window inside a floor, by default
    # labels: per point, the id of its cylinder
    cloud = read_cloud(o / "labels.ply")
    labels = np.asarray(cloud.fields["cylinder"]).astype(int)
    assert len(labels) == run_doc["input"]["points"]
    ids, counts = np.unique(labels[labels > 0], return_counts=True)
    assert set(ids.tolist()) <= {c.id for c in cyl} and len(ids) >= len(cyl) // 2
    # the mesh holds one group per cylinder
    obj = (o / "cylinders.obj").read_text()
    assert sum(1 for line in obj.splitlines() if line.startswith(("o ", "g "))) >= len(cyl)
    # the sequence with det/ and results/, whose tracks name their cylinders
    seq = SequenceFolder(o / "seq-z")
    assert len(seq.read_proposals()) > 0 and len(seq.read_results()) > 0
    from slicetrack.datasets.sidecars import read_result_tracks, read_states
    tracks = read_result_tracks(o / "seq-z" / "results" / "tracks.csv")
    named = {t.cylinder for t in tracks if t.cylinder is not None}
    assert named and named <= {c.id for c in cyl}
    states = read_states(o / "seq-z" / "results" / "states.csv")
    assert {s for _, _, s in states} >= {"Online"} and {s for _, _, s in states} <= {"Online", "Offline",
                                                                                       "Negative", "Positive"}


def test_detections_find_the_plants_cylinders(out):
    truth = [Cylinder.from_json(r) for r in read_truth_cylinders(out / "scene" / "scene.json")]
    det = [Cylinder.from_json(r) for r in read_cylinders_json(out / "out" / "cylinders.json")[0]]
    ev = evaluate_cylinders(det, truth)
    strict = ev.strict.total
    assert strict.recall >= RECALL_GUARD, strict
    assert strict.precision >= PRECISION_GUARD, strict
    p = run("evaluate", "cylinders", str(out / "out"), str(out / "scene" / "scene.json"))
    assert p.returncode == 0 and "strict" in p.stdout and "precision" in p.stdout, p.stderr


def test_evaluate_tracks_scores_the_results_against_gt(out, tmp_path):
    # the detection's own seq-z has no gt; the synthetic sequence of the same plant has
    seq = tmp_path / "seq"
    assert main(["synth", "sequence", str(out / "scene"), "-o", str(seq), "-q"]) == 0
    for sub in ("det", "results"):
        shutil.copytree(out / "out" / "seq-z" / sub, seq / sub)
    p = run("evaluate", "tracks", str(seq))
    assert p.returncode == 0, p.stderr
    assert "MOTA" in p.stdout and "IDF1" in p.stdout and "HOTA" in p.stdout


def test_a_cloud_without_cylinders_gives_an_empty_list(tmp_path):
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 4, (60_000, 2))
    floor = np.c_[xy, rng.normal(0, 0.002, len(xy))]
    wall = np.c_[rng.uniform(0, 4, 40_000), np.full(40_000, 4.0), rng.uniform(0, 2.5, 40_000)]
    np.savetxt(tmp_path / "room.xyz", np.concatenate([floor, wall]), fmt="%.4f")
    p = run("detect", str(tmp_path / "room.xyz"), "-o", str(tmp_path / "out"), "-q")
    assert p.returncode == 0, p.stderr
    rows, _ = read_cylinders_json(tmp_path / "out" / "cylinders.json")
    assert rows == []


def test_bad_input_fails_in_one_line(out, tmp_path):
    flat = tmp_path / "flat.xyz"
    np.savetxt(flat, np.c_[np.random.default_rng(1).uniform(0, 1, (500, 2)), np.zeros(500)], fmt="%.4f")
    cases = []
    cases.append(run("detect", str(flat), "-o", str(tmp_path / "o1"), "-q"))          # too small to slice
    det_only = tmp_path / "det_only"
    from slicetrack.detection.proposals import default_model_dir
    shutil.copytree(default_model_dir(), det_only)
    shutil.rmtree(det_only / "tracker")
    cases.append(run("detect", str(out / "scene" / "cloud.ply"), "-o", str(tmp_path / "o2"), "--model",
                     str(det_only), "-q"))                                              # no tracker part
    corrupt = tmp_path / "corrupt"
    shutil.copytree(default_model_dir(), corrupt)
    (corrupt / "tracker" / "arrays.npz").write_bytes(b"not a zip")
    cases.append(run("detect", str(out / "scene" / "cloud.ply"), "-o", str(tmp_path / "o3"), "--model",
                     str(corrupt), "-q"))                                               # corrupt arrays
    bad_truth = tmp_path / "truth.json"
    bad_truth.write_text(json.dumps({"cylinders": [{"id": 1, "p0": [0, 0], "radius": 1}]}))
    cases.append(run("evaluate", "cylinders", str(out / "out"), str(bad_truth)))      # wrong schema
    for p in cases:
        assert p.returncode == 2, (p.stdout, p.stderr)
        err = p.stderr.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("slicetrack: error:"), p.stderr
    assert "too small" in cases[0].stderr and "tracker" in cases[1].stderr
    assert "arrays.npz" in cases[2].stderr and "truth.json" in cases[3].stderr


def test_the_cloud_let_go_and_read_again_gives_the_same_cylinders(out, tmp_path):
    """By default the cloud is let go after slicing and read again for the recovery; keeping it
    gives the same output, byte for byte."""
    from slicetrack.detection.pipeline import DetectParams, detect_cloud

    stages = []
    run_ = detect_cloud(out / "scene" / "cloud.ply", tmp_path / "kept", params=DetectParams(keep_cloud=True),
                        progress=lambda stage, done, total: stages.append(stage))
    assert "read" not in stages                     # read once, before any progress report
    for name in ("cylinders.csv", "labels.ply", "seq-z/det/det.txt"):
        assert (tmp_path / "kept" / name).read_bytes() == (out / "out" / name).read_bytes(), name
    once = json.loads((out / "out" / "run.json").read_text())
    assert run_.run["input"] == once["input"]


def test_a_cloud_changed_before_it_is_read_again_is_refused(out, tmp_path):
    import os

    from slicetrack.detection.pipeline import DetectParams, detect_cloud
    from slicetrack.errors import CloudFormatError

    cloud = tmp_path / "cloud.ply"
    shutil.copy(out / "scene" / "cloud.ply", cloud)

    touched = []

    def touch(stage, done, total):              # between the first read and the second
        if stage == "tracking" and not touched:
            st = cloud.stat()
            os.utime(cloud, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
            touched.append(stage)

    with pytest.raises(CloudFormatError, match="changed while"):
        detect_cloud(cloud, tmp_path / "out", params=DetectParams(), progress=touch)


def test_a_point_index_changed_before_it_is_read_back_is_refused(out, tmp_path):
    """The slices' index is let go after slicing and read back from ``points.npz`` for the recovery:
    one that no longer fits the slices (here: a frame short) fails in one line, not in the fit."""
    from slicetrack.datasets.sequence import write_point_index
    from slicetrack.detection.pipeline import DetectParams, detect_cloud
    from slicetrack.errors import SequenceError

    swapped = []

    def swap(stage, done, total):               # between the slicing and the recovery
        if stage == "tracking" and not swapped:
            path = tmp_path / "out" / "seq-z" / "points.npz"
            offsets, indices = SequenceFolder(path.parent).point_index()
            write_point_index(path, offsets[:-1], indices[:offsets[-2]])
            swapped.append(stage)

    with pytest.raises(SequenceError, match="points.npz"):
        detect_cloud(out / "scene" / "cloud.ply", tmp_path / "out", params=DetectParams(), progress=swap)
    assert swapped


def test_the_recovery_benchmark_replays_a_detection_exactly(out):
    """``benchmarks/bench_recovery.py``: the saved proposals tracked again and recovered with the
    detection's own parameters give its cylinders exactly (what makes a replayed change stand for a
    detection run with it), and a changed parameter is applied."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_recovery import replay

    args = (str(out / "out"), str(out / "scene" / "scene.json"), str(out / "scene" / "cloud.ply"))
    row = replay(*args, {})
    assert row["same"] and row["replayed"] == row["saved"] and row["saved"]["n_detected"] > 0
    thin = replay(*args, {"max_radius": 0.02})
    assert not thin["same"] and thin["replayed"]["n_detected"] < row["saved"]["n_detected"]
    # --why: the strict misses the bound made are explained by the refused fits that match them,
    # and every false detection by the classes of its points
    why = replay(*args, {"max_radius": 0.02}, why=True)["why"]
    found = set(row["replayed"]["found"])
    made = [m for m in why["missed"] if m["id"] in found]
    assert made and all(m["points"] > 0 for m in made)
    assert any(any("above 0.02 m" in r for r in m["refused"]) for m in made), made
    assert len(why["false"]) == len(thin["replayed"]["false"])
    for f in why["false"]:
        assert f["points"] == sum(n for _, n in f["classes"]) > 0 and f["where"] in thin["replayed"]["false"]
