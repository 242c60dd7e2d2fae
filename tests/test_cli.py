"""The ``slicetrack`` command: info, slice, demo, and one clear line with exit code 2 on bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from slicetrack.cli import main
from slicetrack.datasets import PointCloud, SequenceFolder, read_cloud
from slicetrack.datasets.ply import write_ply
from slicetrack.geometry.sampling import box_surface, cylinder_surface


def run(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "slicetrack.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def contract_check(shared, cloud_ply, seq) -> dict:
    p = subprocess.run([sys.executable, str(shared / "tools" / "contract_check.py"), "slicing", str(cloud_ply),
                        str(seq)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def unseen_cloud(tmp_path_factory):
    """A cloud no test was written against: random pipes and boxes far from the origin."""
    rng = np.random.default_rng(20261213)
    parts = []
    for _ in range(12):
        p0 = rng.uniform([0, 0, 0], [8, 6, 1])
        p1 = p0 + rng.normal(size=3) * 3
        parts.append(cylinder_surface(p0, p1, rng.uniform(0.03, 0.4), 3000, rng))
    parts.append(box_surface([1, 1, 0], [3, 2, 1.5], 800, rng))
    xyz = np.concatenate(parts) + [345_678.0, 5_432_100.0, 210.0]
    path = tmp_path_factory.mktemp("unseen") / "unseen.ply"
    write_ply(path, PointCloud.from_absolute(xyz))
    return path


@pytest.mark.parametrize("axis", ["z", "x", "0.4,-0.3,0.87"])
def test_slice_passes_the_independent_contract_check(shared, unseen_cloud, tmp_path, axis):
    assert main(["slice", str(unseen_cloud), "-o", str(tmp_path / "seq"), "--axis", axis, "-q"]) == 0
    res = contract_check(shared, unseen_cloud, tmp_path / "seq")
    assert res["seqinfo_keys_ok"] and res["count_rel_err"] < 1e-3 and res["min_pixel_iou"] > 0.99


def test_streamed_slicing_equals_whole(unseen_cloud, tmp_path):
    assert main(["slice", str(unseen_cloud), "-o", str(tmp_path / "a"), "-q"]) == 0
    assert main(["slice", str(unseen_cloud), "-o", str(tmp_path / "b"), "-q", "--chunk-points", "7000"]) == 0
    a, b = SequenceFolder(tmp_path / "a"), SequenceFolder(tmp_path / "b")
    for x, y in zip(a.point_index(), b.point_index()):
        np.testing.assert_array_equal(x, y)
    assert a.slices_json() == b.slices_json()
    np.testing.assert_array_equal(a.read_image(5), b.read_image(5))


@pytest.mark.parametrize("name", ["pump_room.e57", "lamppost.pcd", "pine_tree.laz", "table_mug.pcd"])
def test_slice_real_scans(shared, real, tmp_path, name):
    seq = tmp_path / "seq"
    assert main(["slice", str(real / name), "-o", str(seq), "-q", "--pixel", "0.02"]) == 0
    ply = write_ply(tmp_path / "cloud.ply", read_cloud(real / name))
    contract_check(shared, ply, seq)
    meta = SequenceFolder(seq).slices_json()
    assert meta["source"]["points"] == len(read_cloud(real / name))
    assert meta["source"]["hash"].startswith("blake2b:")


def test_info_prints_points_bounds_fields_origin(real, capsys):
    assert main(["info", str(real / "pump_room.e57")]) == 0
    out = capsys.readouterr().out
    for word in ("155,201", "bounds", "origin", "intensity", "rgb", "e57"):
        assert word in out


def test_demo_writes_sequence_and_contact_sheet(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path / "demo"), "-q"]) == 0
    out = capsys.readouterr().out
    assert "contact_sheet.png" in out and (tmp_path / "demo" / "contact_sheet.png").stat().st_size > 1000
    seq = SequenceFolder(tmp_path / "demo" / "seq-z")
    assert seq.frames >= 25 and seq.check_images() == []
    assert main(["demo", "-o", str(tmp_path / "demo"), "-q"]) == 0   # re-running replaces the same sequence


def _bad_inputs(tmp):
    (tmp / "empty.ply").write_bytes(b"")
    (tmp / "bad.pcd").write_text("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 5\nDATA binary\n")
    (tmp / "nan.xyz").write_text("nan nan nan\n")
    (tmp / "flat.xyz").write_text("0 0 0\n1 1 0\n")
    (tmp / "ok.xyz").write_text("0 0 0\n1 1 1\n")
    (tmp / "scan.rcp").write_bytes(b"autodesk")
    (tmp / "other").mkdir()
    (tmp / "other" / "notes.txt").write_text("not a sequence")
    return [
        (["slice", str(tmp / "missing.ply"), "-o", str(tmp / "o1")], "no such file"),
        (["slice", str(tmp / "empty.ply"), "-o", str(tmp / "o2")], "empty"),
        (["slice", str(tmp / "bad.pcd"), "-o", str(tmp / "o3")], "truncated"),
        (["slice", str(tmp / "nan.xyz"), "-o", str(tmp / "o4")], "no finite point"),
        (["slice", str(tmp / "flat.xyz"), "-o", str(tmp / "o5")], "less than one interval"),
        (["slice", str(tmp / "ok.xyz"), "-o", str(tmp / "o6"), "--axis", "0,0,0"], "zero length"),
        (["slice", str(tmp / "ok.xyz"), "-o", str(tmp / "o7"), "--interval", "0"], "interval"),
        (["slice", str(tmp / "ok.xyz"), "-o", str(tmp / "o8"), "--pixel", "-1"], "pixel"),
        (["slice", str(tmp / "ok.xyz"), "-o", str(tmp / "o9"), "--half-width", "0.05"], "half-width"),
        (["slice", str(tmp / "ok.xyz"), "-o", str(tmp / "other")], "not a sequence folder"),
        (["slice", str(tmp / "ok.xyz.gz"), "-o", str(tmp / "o10")], "no such file"),
        (["slice", str(tmp / "scan.rcp"), "-o", str(tmp / "o11")], "unknown point-cloud format '.rcp'"),
        (["info", str(tmp / "bad.pcd")], "truncated"),
    ]


def test_bad_input_is_one_line_exit_2_no_output(tmp_path):
    for argv, problem in _bad_inputs(tmp_path):
        p = run(*argv)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2, (argv, p.stderr)
        assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
        assert problem in lines[0], (problem, lines[0])
        out = argv[argv.index("-o") + 1] if "-o" in argv else None
        if out and not out.endswith("other"):
            assert not (tmp_path / out).exists(), out
    # nothing half-written: no staging folders left behind
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_different_sequence_in_output_is_refused(unseen_cloud, tmp_path, real):
    assert main(["slice", str(unseen_cloud), "-o", str(tmp_path / "seq"), "-q"]) == 0
    p = run("slice", str(real / "lamppost.pcd"), "-o", str(tmp_path / "seq"), "-q")
    assert p.returncode == 2 and "different sequence" in p.stderr
    p = run("slice", str(unseen_cloud), "-o", str(tmp_path / "seq"), "-q", "--axis", "x")
    assert p.returncode == 2 and "different sequence" in p.stderr


def test_slicing_never_imports_qt(unseen_cloud, tmp_path):
    code = ("import sys; from slicetrack.cli import main; "
            f"main(['slice', {str(unseen_cloud)!r}, '-o', {str(tmp_path / 's')!r}, '-q']); "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('PySide6', 'pyvista', 'pyvistaqt', 'vtk')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
