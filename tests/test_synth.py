"""The synthesiser: exact truth, the contract's files, determinism and bad parameters."""

from __future__ import annotations

import csv
import hashlib
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from slicetrack.cli import main
from slicetrack.datasets import SequenceFolder, read_cloud
from slicetrack.errors import ParameterError
from slicetrack.geometry.orientation import axis_angle_deg
from slicetrack.synth.cylinders import CylinderSpec, synth_cylinder
from slicetrack.synth.layout import lay_out
from slicetrack.synth.patches import INDEX_COLUMNS, PatchParams, cylinder_patches, generate_patches
from slicetrack.synth.presets import get_preset
from slicetrack.synth.primitives import PrimitiveTable
from slicetrack.synth.raycast import build_grid, cast_station_band, station_rays


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene") / "plant"
    assert main(["synth", "scene", "--preset", "small", "--seed", "11", "--noise", "2", "-o", str(out), "-q"]) == 0
    return out


# ---------------------------------------------------------------------- the ray caster
def test_every_solid_is_hit_on_its_surface_and_occludes():
    t = PrimitiveTable()
    t.aabox((-10, -10, -0.2), (10, 10, 0.0), semantic="floor")                  # 0
    t.tube((3, 0, 0), (3, 0, 3), 0.4, instance=1)                              # 1
    t.sphere((0, 3, 1), 0.5)                                                   # 2
    t.cone((-3, 0, 0), (-3, 0, 2), 0.4, 0.1)                                   # 3
    t.disc((0, -3, 1), (0, 1, 0), 0.5, r_in=0.2)                               # 4
    t.box((6, 0, 1), (0.2, 0.2, 1.0))                                          # 5: right behind the tube
    arrays = t.arrays()
    grid = build_grid(arrays, t.aabbs(), cell=0.5)
    step = np.radians(0.2)
    _, n_el, _ = station_rays(step)
    pts, solid = cast_station_band(grid, np.array([0.0, 0.0, 1.5]), step=step, rows=(0, n_el))
    on = {k: pts[solid == k] for k in range(6)}
    assert np.abs(on[0][:, 2]).max() < 1e-9
    np.testing.assert_allclose(np.hypot(on[1][:, 0] - 3, on[1][:, 1]), 0.4, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(on[2] - [0, 3, 1], axis=1), 0.5, atol=1e-9)
    np.testing.assert_allclose(np.hypot(on[3][:, 0] + 3, on[3][:, 1]), 0.4 - 0.15 * on[3][:, 2], atol=1e-9)
    rr = np.hypot(on[4][:, 0], on[4][:, 2] - 1)
    assert np.all((rr >= 0.2 - 1e-9) & (rr <= 0.5 + 1e-9)) and np.abs(on[4][:, 1] + 3).max() < 1e-9
    assert all(len(on[k]) > 100 for k in range(5))
    # the tube faces the station: only its near side is seen, and it hides the box behind it
    assert (on[1][:, 0] < 3 + 1e-9).all()
    assert len(on[5]) == 0


def test_holes_let_rays_through():
    t = PrimitiveTable()
    # the frame of a tube along +y has e1 = -z, e2 = -x: an arc of r pi/2 faces the station at the origin
    t.tube((2, -1, 0), (2, 1, 0), 0.5, instance=1, holes=[(1.0, 0.5 * np.pi / 2, 0.3, 0.3)])
    arrays = t.arrays()
    grid = build_grid(arrays, t.aabbs())
    step = np.radians(0.2)
    _, n_el, _ = station_rays(step)
    pts, solid = cast_station_band(grid, np.zeros(3), step=step, rows=(0, n_el))
    assert len(pts) > 100
    assert (pts[:, 0] > 2).any()   # through the hole, the inside of the far wall


# ---------------------------------------------------------------------- scenes
def test_scene_folder_follows_the_contract(scene):
    doc = json.loads((scene / "scene.json").read_text())
    for key in ("cylinders", "distractors", "noise_percent", "seed", "preset", "units"):
        assert key in doc
    assert doc["units"] == "m" and doc["preset"] == "small" and doc["seed"] == 11
    cloud = read_cloud(scene / "cloud.ply")
    assert len(cloud) < 1_000_000 and {"instance", "semantic"} <= set(cloud.fields)
    assert cloud.fields["instance"].dtype == np.int32 and cloud.fields["semantic"].dtype == np.uint8
    ids = {c["id"] for c in doc["cylinders"]}
    assert set(np.unique(cloud.fields["instance"])) - {0} <= ids
    assert (scene / "preview.png").exists()
    radii = [c["radius"] for c in doc["cylinders"]]
    assert min(radii) <= 0.1 and max(radii) >= 0.3


def test_truth_points_lie_on_their_cylinder(scene):
    doc = json.loads((scene / "scene.json").read_text())
    cloud = read_cloud(scene / "cloud.ply")
    xyz, inst = cloud.absolute(), cloud.fields["instance"]
    noise = doc["noise_percent"] / 100
    for cyl in doc["cylinders"]:
        mine = xyz[inst == cyl["id"]]
        if not len(mine):
            continue
        p0, p1, r = np.asarray(cyl["p0"]), np.asarray(cyl["p1"]), cyl["radius"]
        w = (p1 - p0) / np.linalg.norm(p1 - p0)
        q = mine - p0
        along = q @ w
        dist = np.linalg.norm(q - along[:, None] * w, axis=1)
        sigma = noise * r
        assert np.abs(dist - r).max() < 6 * sigma * np.sqrt(3) + 1e-6, cyl["id"]
        assert along.min() > -6 * sigma * np.sqrt(3) - 1e-6 and along.max() < cyl["length"] + 6 * sigma * 2


def test_same_seed_gives_byte_identical_scene(scene, tmp_path):
    assert main(["synth", "scene", "--preset", "small", "--seed", "11", "--noise", "2", "-o", str(tmp_path / "b"),
                 "-q"]) == 0
    assert _sha(scene / "cloud.ply") == _sha(tmp_path / "b" / "cloud.ply")
    a = json.loads((scene / "scene.json").read_text())
    b = json.loads((tmp_path / "b" / "scene.json").read_text())
    assert a == b


def test_layouts_differ_by_seed_and_presets_scale():
    a, b = lay_out(get_preset("small"), seed=1), lay_out(get_preset("small"), seed=2)
    assert [c["p0"] for c in a.cylinders] != [c["p0"] for c in b.cylinders]
    large = lay_out(get_preset("large"), seed=0)
    assert len(large.cylinders) >= 300
    kinds = {c["kind"] for c in large.cylinders}
    assert {"pipe", "vessel"} <= kinds
    axes = np.array([np.subtract(c["p1"], c["p0"]) for c in large.cylinders])
    ang = axis_angle_deg(axes, np.array([0, 0, 1.0]))
    assert (ang < 1).sum() > 20 and (ang > 89).sum() > 100 and ((ang > 10) & (ang < 80)).sum() >= 3


def test_every_straight_pipe_is_truth():
    """Seed 36 of the small preset runs out of its cylinder budget between the two sides of a flange
    pair: the far side is a straight pipe too, so it is truth (it was left out of the truth before)."""
    from slicetrack.synth.primitives import SEMANTIC, TUBE

    preset = get_preset("small")
    lay = lay_out(preset, seed=36)
    t = lay.table
    pipes = [i for i in range(len(t)) if t.kinds[i] == TUBE and t.semantic[i] == SEMANTIC["pipe"]]
    assert pipes and all(t.instance[i] > 0 for i in pipes)
    assert len(lay.cylinders) == preset.cylinders + 1
    last = lay.cylinders[-1]
    assert last["holes"] == 0 and last["kind"] == "pipe"


@pytest.mark.parametrize("axis", ["z", "x"])
def test_sequence_gt_passes_the_independent_check(shared, scene, tmp_path, axis):
    seq = tmp_path / f"seq-{axis}"
    assert main(["synth", "sequence", str(scene), "-o", str(seq), "--axis", axis, "-q"]) == 0
    p = subprocess.run([sys.executable, str(shared / "tools" / "contract_check.py"), "sequence-gt", str(scene),
                        str(seq)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["frac_iou_ge_0.8"] == 1.0 and res["gt_without_points"] == 0
    folder = SequenceFolder(seq)
    gt, tracks = folder.read_gt(), folder.read_tracks()
    doc = json.loads((scene / "scene.json").read_text())
    cyl = {c["id"]: c for c in doc["cylinders"]}
    d = np.array([0, 0, 1.0]) if axis == "z" else np.array([1.0, 0, 0])
    for t in tracks:
        c = cyl[t.cylinder_id]
        ang = axis_angle_deg(np.subtract(c["p1"], c["p0"]), d)
        assert t.orientation == ("invariant" if ang <= 70 else "variant")
    assert set(gt.column("flag")) <= {0.0, 1.0}
    vis = gt.column("visibility")
    assert (vis >= 0).all() and (vis <= 1).all() and vis.mean() > 0.2
    np.testing.assert_array_equal(folder.read_keyframes(), np.stack([gt.frame, gt.ids], 1))


# ---------------------------------------------------------------------- cylinders and patches
def test_synthetic_cylinder_visibility_and_noise():
    rng = np.random.default_rng(0)
    full, _ = synth_cylinder(CylinderSpec(0.2, 1.0, scanners=0, noise_percent=0), rng)
    seen, info = synth_cylinder(CylinderSpec(0.2, 1.0, scanners=1, noise_percent=0, falloff=False), rng)
    np.testing.assert_allclose(np.hypot(full[:, 0], full[:, 1]), 0.2, atol=1e-12)
    assert 0.4 < len(seen) / len(full) < 0.6   # one scanner sees about half the shell
    s = info["scanners"][0]
    normals = np.c_[seen[:, :2] / 0.2, np.zeros(len(seen))]
    assert (np.einsum("ij,ij->i", s - seen, normals) > 0).all()
    noisy, _ = synth_cylinder(CylinderSpec(0.2, 1.0, scanners=0, noise_percent=5), rng)
    assert 0.007 < np.std(np.hypot(noisy[:, 0], noisy[:, 1]) - 0.2) < 0.013
    holed, _ = synth_cylinder(CylinderSpec(0.2, 1.0, scanners=0, holes=3, noise_percent=0), rng)
    assert len(holed) < 0.97 * len(full)


def test_patch_labels_follow_the_rule():
    patches = cylinder_patches(CylinderSpec(0.1, 1.5), count=60, params=PatchParams(), seed=3)
    assert len(patches) >= 40
    for p in patches:
        assert p.label == ("invariant" if p.angle <= 70 else "variant")
        assert p.image.dtype == np.uint8 and (p.image > 0).any()
        assert 0 <= p.plane_offset <= 0.75 + 1e-9 and abs(p.axis_offset) <= 0.1 + 1e-9
        assert p.angle % 5 == 0
    labels = {p.label for p in patches}
    assert labels == {"invariant", "variant"}
    flat = [p for p in patches if p.angle == 0]
    for p in flat:   # a square cut of a 10 cm pipe: about 20 px across
        assert 18 <= max(p.image.shape) <= 28


def test_patch_folder(tmp_path):
    meta = generate_patches(tmp_path / "p", cylinders=4, per_cylinder=6, negatives=1.0, seed=5)
    rows = list(csv.DictReader(open(tmp_path / "p" / "index.csv")))
    assert tuple(rows[0].keys()) == INDEX_COLUMNS
    assert len(rows) == meta["patches"] == len(list((tmp_path / "p" / "img").iterdir()))
    labels = {r["label"] for r in rows}
    assert labels <= {"invariant", "variant", "negative"} and "negative" in labels
    kinds = {r["kind"] for r in rows if r["label"] == "negative"}
    assert {"sphere", "ibeam", "plane"} <= kinds
    for r in rows[:20]:
        img = cv2.imread(str(tmp_path / "p" / "img" / r["file"]), cv2.IMREAD_UNCHANGED)
        assert img.shape == (int(r["height"]), int(r["width"])) and float(r["pixel"]) == 0.01
    saved = json.loads((tmp_path / "p" / "patches.json").read_text())
    assert saved["params"]["render"]["mode"] == "log"
    again = generate_patches(tmp_path / "q", cylinders=4, per_cylinder=6, negatives=1.0, seed=5)
    assert again["counts"] == meta["counts"]
    assert _sha(tmp_path / "p" / "index.csv") == _sha(tmp_path / "q" / "index.csv")
    for r in rows:
        assert _sha(tmp_path / "p" / "img" / r["file"]) == _sha(tmp_path / "q" / "img" / r["file"])


@pytest.mark.parametrize("argv, problem", [
    (["synth", "scene", "--preset", "huge"], "does not exist"),
    (["synth", "scene", "--noise", "-1"], "noise"),
    (["synth", "scene", "--density", "0"], "density"),
    (["synth", "patches", "--angle-step", "0"], "angle-step"),
    (["synth", "patches", "--plane-step", "-0.01"], "plane-step"),
    (["synth", "patches", "--axis-step", "0"], "axis-step"),
    (["synth", "patches", "--cylinders", "0"], "at least 1"),
])
def test_bad_synth_parameters(tmp_path, argv, problem):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "slicetrack.cli", *argv, "-o", str(out), "-q"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and problem in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not out.exists() and not [q for q in tmp_path.iterdir() if q.name.startswith(".")]


def test_negative_radius_is_refused():
    with pytest.raises(ParameterError, match="radius"):
        CylinderSpec(-0.1, 1.0)
    with pytest.raises(ParameterError, match="density"):
        CylinderSpec(0.1, 1.0, density=0)
