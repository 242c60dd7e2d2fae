"""The benchmark baselines (benchmarks/baselines): the plain floor and CGAL's Efficient RANSAC."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from baselines.efficient_ransac import parse_shape  # noqa: E402
from baselines.plain_floor import PlainFloorParams, merge_duplicates, plain_floor  # noqa: E402

from slicetrack.datasets.pointcloud import PointCloud  # noqa: E402
from slicetrack.geometry.cylinders import Cylinder, cylinders_match  # noqa: E402
from slicetrack.geometry.sampling import cylinder_surface  # noqa: E402

V1 = Cylinder(1, (1.0, 1.0, 0.0), (1.0, 1.0, 2.0), 0.1)
V2 = Cylinder(2, (3.0, 1.5, 0.2), (3.0, 1.5, 1.8), 0.05)
H = Cylinder(3, (0.5, 3.0, 1.0), (3.5, 3.0, 1.0), 0.08)


def _cloud(offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    rng = np.random.default_rng(7)
    parts = [cylinder_surface(c.p0, c.p1, c.radius, 3000.0, rng) for c in (V1, V2, H)]
    pts = np.concatenate(parts)
    pts += rng.normal(scale=0.0005, size=pts.shape)
    return pts + np.asarray(offset)


def _found(truth: Cylinder, detected: list[Cylinder]) -> list[Cylinder]:
    return [d for d in detected if cylinders_match(d, truth)]


def test_floor_z_finds_the_vertical_cylinders():
    det = plain_floor(_cloud(), axes="z")
    for t in (V1, V2):
        hits = _found(t, det)
        assert len(hits) == 1, (t, det)
        assert abs(hits[0].radius - t.radius) <= 0.1 * t.radius
    assert not _found(H, det)


def test_floor_x_finds_the_horizontal_cylinder():
    det = plain_floor(_cloud(), axes="x")
    hits = _found(H, det)
    assert len(hits) == 1, det
    assert abs(hits[0].radius - H.radius) <= 0.1 * H.radius
    assert hits[0].orientation == "invariant" and hits[0].n_points > 0


def test_floor_xyz_merges_and_keeps_input_coordinates():
    offset = np.array([500000.0, 4000000.0, 100.0])
    pts = _cloud(offset)
    origin = np.floor(pts.min(axis=0))
    cloud = PointCloud((pts - origin).astype(np.float32), origin)
    stats: dict = {}
    det = plain_floor(cloud, axes="xyz", stats=stats)
    assert set(stats) == {"x", "y", "z", "merged"}
    for t in (V1, V2, H):
        moved = Cylinder(t.id, t.p0 + offset, t.p1 + offset, t.radius)
        assert len(_found(moved, det)) == 1, (moved, det)
    assert [c.id for c in det] == list(range(1, len(det) + 1))


def test_merge_keeps_the_better_supported_duplicate():
    a = Cylinder(1, (0, 0, 0), (0, 0, 2), 0.1, n_points=100)
    b = Cylinder(2, (0.001, 0, 0.05), (0.001, 0, 1.95), 0.101, n_points=300)
    c = Cylinder(3, (2, 0, 0), (2, 0, 2), 0.1, n_points=50)
    merged = merge_duplicates([a, b, c])
    assert len(merged) == 2
    assert merged[0].n_points == 300 and merged[1].n_points == 50


def test_floor_params_are_validated():
    with pytest.raises(ValueError):
        PlainFloorParams(half_width=0.06)
    assert plain_floor(np.zeros((2, 3)), axes="z") == []


def test_parse_cgal_shape_text():
    text = ("Type: cylinder center: (9.33285e-06, -2.41607e-05, 0.0716613) axis: (-2.48097e-05, "
            "3.72687e-06, -1) radius:0.100026 #Pts: 25195")
    centre, axis, radius, n = parse_shape(text)
    assert np.allclose(centre, [9.33285e-06, -2.41607e-05, 0.0716613])
    assert np.allclose(axis, [-2.48097e-05, 3.72687e-06, -1])
    assert radius == pytest.approx(0.100026) and n == 25195
    assert parse_shape("Type: plane (0, 0, 1)x - 0.5= 0 #Pts: 10") is None


def test_efficient_ransac_finds_a_cylinder():
    pytest.importorskip("CGAL.CGAL_Shape_detection")
    from baselines.efficient_ransac import efficient_ransac

    rng = np.random.default_rng(3)
    pts = cylinder_surface(V1.p0, V1.p1, V1.radius, 3000.0, rng)
    det = efficient_ransac(pts)
    hits = _found(V1, det)
    assert len(hits) >= 1, det
    assert abs(hits[0].radius - V1.radius) <= 0.1 * V1.radius


def test_efficient_ransac_without_cgal_says_how_to_install(monkeypatch):
    from baselines.efficient_ransac import efficient_ransac

    for name in [m for m in sys.modules if m == "CGAL" or m.startswith("CGAL.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "CGAL", None)
    with pytest.raises(ImportError, match="pip install cgal"):
        efficient_ransac(np.zeros((100, 3)))
