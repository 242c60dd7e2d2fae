"""Slicing against the contract of DESIGN.md section 3, checked analytically and by brute force."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.datasets import PointCloud
from slicetrack.errors import EmptyCloudError, ParameterError
from slicetrack.geometry.sampling import cylinder_surface, rectangle
from slicetrack.slicing import SliceMapping, SliceParams, axis_basis, parse_axis, slice_chunks, slice_cloud


def mask_slicer(points: np.ndarray, params: SliceParams):
    """The plain per-frame boolean-mask reading of the contract, in float64."""
    u, v, d = axis_basis(params.axis)
    a, b, c = points @ u, points @ v, points @ d
    L = int(np.floor((c.max() - c.min()) / params.interval))
    frames = []
    for i in range(1, L + 1):
        m = np.abs(c - (c.min() + i * params.interval)) <= params.half_width
        col = np.floor((a[m] - a.min()) / params.pixel).astype(int)
        row = np.floor((b.max() - b[m]) / params.pixel).astype(int)
        frames.append((np.nonzero(m)[0], col, row))
    return L, frames


def test_vertical_cylinder_gives_a_ring_in_every_frame():
    rng = np.random.default_rng(0)
    r, pixel = 0.25, 0.01
    pts = cylinder_surface((2.0, 3.0, 0.0), (2.0, 3.0, 2.0), r, 20000, rng)
    pts = np.concatenate([pts, [[0, 0, 0], [4, 6, 2]]])  # corners fix a_min = 0, b_max = 6
    res = slice_cloud(pts, params=SliceParams(pixel=pixel))
    m = res.mapping
    assert m.frames == 20  # L = floor(H / interval), H = 2 m
    for i in range(1, m.frames + 1):
        cols, rows = res.frame_pixels(i)
        centre_col, centre_row = 2.0 / pixel, (6.0 - 3.0) / pixel
        radius_px = np.hypot(cols + 0.5 - centre_col, rows + 0.5 - centre_row)
        ring = radius_px[radius_px < 40]  # the ring, not the corner points
        assert len(ring) > 100
        assert abs(np.median(ring) - r / pixel) < 1.0
        assert ring.max() - ring.min() < 2.5


def test_horizontal_cylinder_only_near_its_axis_height():
    rng = np.random.default_rng(1)
    r, z0, hw = 0.15, 1.23, 0.035
    pipe = cylinder_surface((0, 1, z0), (3, 1, z0), r, 40000, rng)
    floor = rectangle((0, 0, 0), (3, 0, 0), (0, 2, 0), 500, rng)
    roof = rectangle((0, 0, 2.5), (3, 0, 0), (0, 2, 0), 500, rng)
    cloud = PointCloud.from_absolute(np.concatenate([pipe, floor, roof]))
    res = slice_cloud(cloud, params=SliceParams(half_width=hw))
    is_pipe = np.zeros(len(cloud), bool)
    is_pipe[: len(pipe)] = True
    for i in range(1, res.frames + 1):
        zi = float(res.mapping.frame_c(i))
        has_pipe = is_pipe[res.frame_indices(i)].any()
        if abs(zi - z0) < r + hw - 0.005:
            assert has_pipe, (i, zi)
        elif abs(zi - z0) > r + hw + 0.005:
            assert not has_pipe, (i, zi)


@pytest.mark.parametrize("axis, u, v", [
    ("z", (1, 0, 0), (0, 1, 0)),
    ("-z", (1, 0, 0), (0, -1, 0)),
    ("x", (0, 1, 0), (0, 0, 1)),
    ("y", (-1, 0, 0), (0, 0, 1)),
])
def test_image_axes_follow_the_contract(axis, u, v):
    bu, bv, bd = axis_basis(parse_axis(axis))
    np.testing.assert_allclose(bu, u, atol=1e-12)
    np.testing.assert_allclose(bv, v, atol=1e-12)


def test_oblique_axis_basis_is_right_handed_and_upright():
    d = np.array(parse_axis("1,1,1"))
    u, v, dd = axis_basis(d)
    np.testing.assert_allclose(u, np.cross([0, 0, 1], d) / np.linalg.norm(np.cross([0, 0, 1], d)))
    np.testing.assert_allclose(v, np.cross(d, u))
    assert v[2] > 0  # points up
    np.testing.assert_allclose([u @ v, u @ d, v @ d], 0, atol=1e-12)


@pytest.mark.parametrize("axis", ["z", "x", "y", "0.3,-0.5,0.8", "1,1,0"])
def test_matches_the_per_frame_mask_reading(axis):
    rng = np.random.default_rng(7)
    pts = rng.uniform([0, 0, 0], [3, 2, 1.5], (60000, 3))
    params = SliceParams(axis=axis, pixel=0.02)
    res = slice_cloud(pts.astype(np.float32).astype(np.float64), params=params)
    L, frames = mask_slicer(pts.astype(np.float32).astype(np.float64), params)
    assert res.frames == L
    for i, (idx, col, row) in enumerate(frames, start=1):
        got = res.frame_indices(i)
        c, r = res.frame_pixels(i)
        # a frame is ordered by pixel row, by point within a row (the recovery reads rows as runs)
        assert (np.diff(r) >= 0).all()
        same_row = np.diff(r) == 0
        assert (np.diff(got.astype(np.int64))[same_row] > 0).all()
        order = np.argsort(got, kind="stable")
        np.testing.assert_array_equal(got[order], idx)
        assert (c[order] == col).mean() > 0.999 and (r[order] == row).mean() > 0.999
    np.testing.assert_array_equal(res.counts, [len(f[0]) for f in frames])


def test_frame_heights_and_counts():
    # points on exact planes at c = 0.0, 0.1, ... 1.0 plus one at 1.05: L = floor(1.05 / 0.1) = 10
    z = np.repeat(np.round(np.arange(0, 11) * 0.1, 10), 5)
    pts = np.stack([np.tile(np.arange(5) * 0.1, 11), np.zeros(55), z], 1)
    pts = np.concatenate([pts, [[0, 0, 1.05]]])
    res = slice_cloud(pts)
    m = res.mapping
    assert m.frames == 10 and m.c_min == 0.0
    np.testing.assert_allclose(m.frame_c(np.arange(1, 11)), np.arange(1, 11) * 0.1)
    assert list(res.counts) == [5] * 10   # the plane at c = 0 belongs to no frame (i starts at 1)
    assert m.counts == tuple(res.counts)


def test_pixel_world_pixel_round_trip():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-4, 4, (5000, 3)) + [1000.0, -200.0, 50.0]
    for axis in ("z", "x", "0.2,0.4,0.9"):
        res = slice_cloud(pts, params=SliceParams(axis=axis, pixel=0.05))
        m = res.mapping
        colrowframe = m.world_to_pixel(pts)
        back = m.pixel_to_world(*colrowframe.T)
        np.testing.assert_allclose(back, pts, atol=1e-9)
        # and the pixel the slicer chose is the floor of the mapping's continuous pixel
        for i in (1, m.frames // 2, m.frames):
            idx = res.frame_indices(i)
            cols, rows = res.frame_pixels(i)
            np.testing.assert_array_equal(cols, np.floor(colrowframe[idx, 0]).astype(int))
            np.testing.assert_array_equal(rows, np.floor(colrowframe[idx, 1]).astype(int))
            np.testing.assert_array_equal(m.frame_of_c(m.world_to_abc(pts[idx])[:, 2]), i)


def test_mapping_json_round_trip():
    res = slice_cloud(np.random.default_rng(3).uniform(0, 1, (1000, 3)), source={"path": "x"})
    doc = res.mapping.to_json()
    for key in ("axis", "u", "v", "origin", "a_min", "b_max", "pixel", "interval", "half_width", "c_min",
                "frames", "counts", "render", "source"):
        assert key in doc
    back = SliceMapping.from_json(doc)
    assert back.to_json() == doc


def test_render_levels():
    pts = np.array([[0, 0, 0], [0.005, 0.005, 0.1]] + [[0.5, 0.5, 0.1]] * 20 + [[1, 1, 0.3]], float)
    res = slice_cloud(pts)
    img = res.render(1)
    assert img.dtype == np.uint8 and img.shape == (res.mapping.height, res.mapping.width)
    (c1, r1, _), (c2, r2, _) = np.floor(res.mapping.world_to_pixel(pts[[1, 2]])).astype(int)
    assert (c1, r1) == (0, res.mapping.height - 2)   # b_max - 0.005 is in the second row from the bottom
    assert img[r1, c1] == 64 and img[r2, c2] == 255   # one point: floor level; 20 >= saturate: white
    assert (img > 0).sum() == 2


def test_chunked_equals_whole():
    rng = np.random.default_rng(4)
    cloud = PointCloud.from_absolute(rng.uniform(0, 5, (300_000, 3)))
    whole = slice_cloud(cloud, params=SliceParams(axis="x"))
    parts = [cloud.subset(slice(s, s + 70_000)) for s in range(0, len(cloud), 70_000)]
    chunked = slice_chunks(lambda: iter(parts), params=SliceParams(axis="x"))
    np.testing.assert_array_equal(chunked.offsets, whole.offsets)
    np.testing.assert_array_equal(chunked.indices, whole.indices)
    np.testing.assert_array_equal(chunked.pixels, whole.pixels)


@pytest.mark.parametrize("kwargs, problem", [
    ({"interval": 0}, "interval"),
    ({"interval": -1}, "interval"),
    ({"pixel": 0}, "pixel"),
    ({"pixel": float("nan")}, "pixel"),
    ({"half_width": 0.05}, "half-width"),
    ({"half_width": 0.0}, "half-width"),
    ({"axis": "0,0,0"}, "zero length"),
    ({"axis": "w"}, "axis"),
    ({"axis": "1,2"}, "three"),
])
def test_bad_parameters(kwargs, problem):
    with pytest.raises(ParameterError, match=problem):
        SliceParams(**kwargs)


def test_flat_cloud_has_no_frame():
    pts = np.random.default_rng(0).uniform(0, 1, (100, 3)) * [1, 1, 0]
    with pytest.raises(ParameterError, match="less than one interval"):
        slice_cloud(pts)
    with pytest.raises(EmptyCloudError):
        slice_cloud(np.full((3, 3), np.nan))


@pytest.mark.parametrize("axis", ["z", "x", "1,2,3"])
def test_point_pixels_are_the_pixels_the_slicer_wrote(axis):
    """The recovery's pixel of a point (FramePoints.get) is the one the slices were rendered from."""
    from slicetrack.detection.track_fit import FramePoints
    from slicetrack.slicing.kernels import point_pixels

    rng = np.random.default_rng(5)
    xyz = (rng.uniform(-3, 3, (200_000, 3)) * (1, 0.5, 2)).astype(np.float32)
    result = slice_cloud(PointCloud(xyz, np.zeros(3)), params=SliceParams(axis=parse_axis(axis), pixel=0.013))
    m = result.mapping
    idx = result.indices
    col, row = np.empty(len(idx), np.int32), np.empty(len(idx), np.int32)
    point_pixels(xyz, idx, np.stack([m.u, m.v, m.axis]).astype(np.float64), m.a_min, m.b_max, m.pixel, col, row)
    assert len(idx) > 50_000
    assert col.min() >= 0 and row.min() >= 0 and col.max() < m.width + 1 and row.max() < m.height + 1
    flat = np.clip(row, 0, m.height - 1).astype(np.int64) * m.width + np.clip(col, 0, m.width - 1)
    np.testing.assert_array_equal(flat, result.pixels)
    fp = FramePoints(xyz, m, result.offsets, result.indices)
    f = int(np.argmax(np.diff(result.offsets))) + 1
    got_idx, got_col, got_row = fp.get(f)
    span = slice(result.offsets[f - 1], result.offsets[f])
    np.testing.assert_array_equal(got_idx, idx[span])
    np.testing.assert_array_equal(got_col, col[span])
    np.testing.assert_array_equal(got_row, row[span])


def test_large_frames_are_ordered_by_row_in_place_as_small_ones_through_a_copy(monkeypatch):
    """Above ``SORT_IN_PLACE`` entries a frame is permuted into its rows in place and each row sorted
    by point index: the same order as the stable counting sort of a copy (the fill writes a frame's
    indices ascending); a frame whose indices do not ascend still takes the copy."""
    from slicetrack.slicing import kernels

    rng = np.random.default_rng(4)
    width, height = 37, 23
    sizes = [0, 1, 2, 9, 300, 5000, 40]
    offsets = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    indices = np.concatenate([np.sort(rng.choice(10**6, n, replace=False)) for n in sizes]).astype(np.int32)
    pixels = rng.integers(0, width * height, len(indices)).astype(np.int32)
    pixels[offsets[4]:offsets[4] + 50] = 3 * width + 5          # one crowded row
    # the reference: each frame stably sorted by row
    want_i, want_p = indices.copy(), pixels.copy()
    for a, b in zip(offsets[:-1], offsets[1:]):
        order = np.argsort(pixels[a:b] // width, kind="stable")
        want_i[a:b], want_p[a:b] = indices[a:b][order], pixels[a:b][order]
    compiled_i, compiled_p = indices.copy(), pixels.copy()   # every frame under the compiled limit
    kernels.order_by_row(offsets, compiled_i, compiled_p, width, height)
    monkeypatch.setattr(kernels, "SORT_IN_PLACE", 5)        # the Python loop reads the module's limit
    in_place_i, in_place_p = indices.copy(), pixels.copy()
    kernels.order_by_row.py_func(offsets, in_place_i, in_place_p, width, height)
    for got_i, got_p in ((compiled_i, compiled_p), (in_place_i, in_place_p)):
        np.testing.assert_array_equal(got_i, want_i)
        np.testing.assert_array_equal(got_p, want_p)
    # not ascending: the in-place order would sort each row by index, the copy keeps the given order
    shuffled = indices.copy()
    a, b = offsets[5], offsets[6]
    shuffled[a:b] = shuffled[a:b][::-1]
    want = shuffled.copy()
    order = np.argsort(pixels[a:b] // width, kind="stable")
    want[a:b] = shuffled[a:b][order]
    got, pix = shuffled.copy(), pixels.copy()
    kernels.order_by_row.py_func(offsets, got, pix, width, height)
    np.testing.assert_array_equal(got[a:b], want[a:b])
    assert not kernels._ascending(shuffled, a, b) and kernels._ascending(indices, a, b)
