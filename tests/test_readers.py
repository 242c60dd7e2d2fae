"""Point-cloud readers on the real files of shared/data and on small files of every format."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import lzf_literal, write_pcd
from slicetrack.datasets import PointCloud, open_cloud, read_cloud, write_cloud
from slicetrack.datasets.pcd import lzf_decompress
from slicetrack.datasets.ply import PlyWriter, write_ply
from slicetrack.errors import CloudFormatError, EmptyCloudError

# ---------------------------------------------------------------------- real files


@pytest.mark.parametrize("name, points, dropped", [
    ("pump_room.e57", 155_201, 0),
    ("lamppost.pcd", 1_771, 0),
    ("pine_tree.laz", 73_851, 0),
])
def test_real_file_point_counts(real, name, points, dropped):
    cloud = read_cloud(real / name)
    assert len(cloud) == points
    assert cloud.dropped == dropped
    assert np.isfinite(cloud.xyz).all()


def test_table_mug_is_organised_with_nans(real):
    reader = open_cloud(real / "table_mug.pcd")
    assert (reader.width, reader.height, reader.count) == (640, 480, 307_200)
    cloud = reader.read()
    assert len(cloud) + cloud.dropped == 307_200
    assert 0 < cloud.dropped < 307_200
    assert cloud.rgb is not None and cloud.rgb.shape == (len(cloud), 3)
    # the mug PCL's tutorial fits sits near (0.045, 0.093, 0.790): points must be there
    near = np.linalg.norm(cloud.absolute() - [0.0452, 0.0925, 0.7902], axis=1) < 0.06
    assert near.sum() > 500


def test_pump_room_has_intensity_colour_and_grid(real):
    cloud = read_cloud(real / "pump_room.e57")
    assert cloud.intensity is not None and cloud.rgb is not None
    assert {"row", "column"} <= set(cloud.fields)
    lo, hi = cloud.bounds()
    np.testing.assert_allclose(hi - lo, [4.6, 4.5, 3.7], atol=0.1)


def test_pine_tree_laz_matches_its_header(real):
    import laspy

    las = laspy.read(real / "pine_tree.laz")
    cloud = read_cloud(real / "pine_tree.laz")
    np.testing.assert_allclose(cloud.absolute(), np.stack([las.x, las.y, las.z], 1), atol=1e-6)
    np.testing.assert_array_equal(cloud.fields["classification"], np.asarray(las.classification))


# ---------------------------------------------------------------------- small files, every format
@pytest.fixture
def sample() -> PointCloud:
    rng = np.random.default_rng(3)
    xyz = rng.uniform(-5, 5, (500, 3))
    return PointCloud.from_absolute(xyz, intensity=rng.uniform(0, 1000, 500).astype(np.float32),
                                    rgb=rng.integers(0, 256, (500, 3)).astype(np.uint8),
                                    fields={"instance": rng.integers(0, 9, 500).astype(np.int32),
                                            "semantic": rng.integers(0, 5, 500).astype(np.uint8)})


@pytest.mark.parametrize("suffix", [".ply", ".npy"])
def test_writer_round_trip_keeps_every_field(tmp_path, sample, suffix):
    path = write_cloud(tmp_path / f"c{suffix}", sample)
    back = read_cloud(path)
    np.testing.assert_allclose(back.absolute(), sample.absolute(), atol=1e-6)
    np.testing.assert_array_equal(back.rgb, sample.rgb)
    np.testing.assert_allclose(back.intensity, sample.intensity)
    np.testing.assert_array_equal(back.fields["instance"], sample.fields["instance"])
    assert back.fields["instance"].dtype == np.int32
    np.testing.assert_array_equal(back.fields["semantic"], sample.fields["semantic"])


def test_ply_writes_double_for_large_coordinates(tmp_path):
    xyz = np.array([[500_000.123, 4_200_000.456, 12.5], [500_001.0, 4_200_001.0, 13.0]])
    cloud = PointCloud.from_absolute(xyz)
    assert cloud.origin[0] == 500_000 and abs(cloud.xyz).max() < 2
    path = write_ply(tmp_path / "utm.ply", cloud)
    assert b"property double x" in path.read_bytes()[:400]
    back = read_cloud(path)
    np.testing.assert_allclose(back.absolute(), xyz, atol=1e-3)


def test_ply_written_in_chunks_equals_one_write(tmp_path, sample, monkeypatch):
    """write_ply streams the cloud a chunk at a time (its memory stays a few MB): the file is the
    same byte for byte as one write of all the records, extra fields and double coordinates too."""
    import slicetrack.datasets.ply as ply

    labels = np.arange(len(sample), dtype=np.int32) % 7
    far = PointCloud.from_absolute(sample.absolute() + [500_000.0, 4_200_000.0, 0.0])
    for cloud in (sample, far):
        whole = write_ply(tmp_path / "whole.ply", cloud, extra={"cylinder": labels})
        monkeypatch.setattr(ply, "WRITE_CHUNK_POINTS", 7)
        parts = write_ply(tmp_path / "parts.ply", cloud, extra={"cylinder": labels})
        monkeypatch.undo()
        assert parts.read_bytes() == whole.read_bytes()
        back = read_cloud(parts)
        np.testing.assert_array_equal(back.fields["cylinder"], labels)
        np.testing.assert_allclose(back.absolute(), cloud.absolute(), atol=1e-3)


@pytest.mark.parametrize("encoding", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("coord", ["float", "double"])
def test_ply_encodings(tmp_path, encoding, coord):
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-3, 3, (50, 3))
    normals = rng.normal(size=(50, 3))
    order = ">" if encoding == "binary_big_endian" else "<"
    t = "f8" if coord == "double" else "f4"
    rec = np.empty(50, dtype=[("x", order + t), ("y", order + t), ("z", order + t), ("nx", order + "f4"),
                              ("ny", order + "f4"), ("nz", order + "f4"), ("red", "u1"), ("green", "u1"),
                              ("blue", "u1"), ("label", order + "i2")])
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["nx"], rec["ny"], rec["nz"] = normals.T
    rec["red"], rec["green"], rec["blue"] = 10, 20, 30
    rec["label"] = np.arange(50) - 25
    header = (f"ply\nformat {encoding} 1.0\ncomment test\nelement vertex 50\n"
              f"property {coord} x\nproperty {coord} y\nproperty {coord} z\n"
              "property float nx\nproperty float ny\nproperty float nz\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty short label\n"
              "element face 1\nproperty list uchar int vertex_indices\nend_header\n")
    if encoding == "ascii":
        body = "\n".join(" ".join(str(v) for v in row) for row in rec.tolist()) + "\n3 0 1 2\n"
        data = header.encode() + body.encode()
    else:
        data = header.encode() + rec.tobytes() + bytes([3]) + np.array([0, 1, 2], order + "i4").tobytes()
    (tmp_path / "t.ply").write_bytes(data)
    cloud = read_cloud(tmp_path / "t.ply")
    tol = 1e-12 if coord == "double" and encoding != "ascii" else 1e-6
    np.testing.assert_allclose(cloud.absolute(), rec[["x", "y", "z"]].tolist(), atol=max(tol, 1e-6))
    np.testing.assert_array_equal(cloud.rgb, np.tile([10, 20, 30], (50, 1)))
    np.testing.assert_allclose(cloud.fields["nx"], normals[:, 0], atol=1e-6)
    np.testing.assert_array_equal(cloud.fields["label"], np.arange(50) - 25)


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
def test_pcd_kinds_with_organised_nans(tmp_path, data):
    rng = np.random.default_rng(1)
    xyz = rng.uniform(-1, 1, (6 * 4, 3)).astype(np.float32)
    xyz[[2, 7, 11]] = np.nan
    r, g, b = 200, 100, 50
    packed = np.full(24, (r << 16) | (g << 8) | b, dtype=np.uint32).view(np.float32)
    path = write_pcd(tmp_path / "o.pcd", {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "rgb": packed},
                     data=data, width=6, height=4)
    cloud = read_cloud(path)
    assert len(cloud) == 21 and cloud.dropped == 3
    keep = np.isfinite(xyz).all(1)
    np.testing.assert_allclose(cloud.absolute(), xyz[keep], atol=1e-6)
    np.testing.assert_array_equal(cloud.rgb[0], [r, g, b])


def test_lzf_backreference():
    # "abcabcabc": literal "abc" then a back-reference of length 6 at distance 3
    stream = bytes([2]) + b"abc" + bytes([(4 << 5) | 0, 2])
    assert lzf_decompress(stream, 9).tobytes() == b"abcabcabc"
    assert lzf_decompress(lzf_literal(b"x" * 100), 100).tobytes() == b"x" * 100
    with pytest.raises(ValueError):
        lzf_decompress(stream, 12)


def test_las_and_laz_honour_scale_and_offset(tmp_path):
    import laspy

    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets = np.array([630_000.0, 4_830_000.0, 100.0])
    header.scales = np.array([0.001, 0.001, 0.001])
    rng = np.random.default_rng(2)
    xyz = header.offsets + rng.uniform(0, 50, (1000, 3))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    las.intensity = rng.integers(0, 60000, 1000)
    las.red = las.green = las.blue = np.full(1000, 65535, dtype=np.uint16)
    las.classification = np.full(1000, 2, dtype=np.uint8)
    for suffix in (".las", ".laz"):
        las.write(tmp_path / f"p{suffix}")
        cloud = read_cloud(tmp_path / f"p{suffix}")
        assert cloud.origin[0] >= 630_000  # large offsets move into the float64 origin
        np.testing.assert_allclose(cloud.absolute(), xyz, atol=6e-4)   # scale 1 mm: half a step
        assert (cloud.rgb == 255).all() and (cloud.fields["classification"] == 2).all()
        chunks = list(open_cloud(tmp_path / f"p{suffix}").iter_chunks(300))
        assert [len(c) for c in chunks] == [300, 300, 300, 100]
        assert all(np.array_equal(c.origin, cloud.origin) for c in chunks)


def test_e57_applies_every_scan_pose(tmp_path):
    import pye57

    rng = np.random.default_rng(4)
    a = rng.uniform(-1, 1, (200, 3))
    b = rng.uniform(-1, 1, (300, 3))
    path = tmp_path / "two.e57"
    e = pye57.E57(str(path), mode="w")
    e.write_scan_raw({"cartesianX": a[:, 0], "cartesianY": a[:, 1], "cartesianZ": a[:, 2]},
                     rotation=np.array([1.0, 0, 0, 0]), translation=np.array([0.0, 0, 0]))
    # 90 degrees about z: quaternion (cos 45, 0, 0, sin 45), then a shift
    q = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    e.write_scan_raw({"cartesianX": b[:, 0], "cartesianY": b[:, 1], "cartesianZ": b[:, 2]},
                     rotation=q, translation=np.array([10.0, 20.0, 1.0]))
    e.close()
    cloud = read_cloud(path)
    assert len(cloud) == 500
    rotated = np.stack([-b[:, 1], b[:, 0], b[:, 2]], 1) + [10, 20, 1]
    np.testing.assert_allclose(cloud.absolute(), np.concatenate([a, rotated]), atol=1e-5)


@pytest.mark.parametrize("text, expect", [
    ("1 2 3\n4 5 6\n", {"n": 2}),
    ("x,y,z,intensity\n1,2,3,7\n4,5,6,8\n", {"n": 2, "intensity": [7, 8]}),
    ("1;2;3;255;0;0\n", {"n": 1, "rgb": [255, 0, 0]}),
    ("# comment\n1\t2\t3\t9\t1\t2\t3\n", {"n": 1, "intensity": [9], "rgb": [1, 2, 3]}),
    ("1 2 nan\n4 5 6\n", {"n": 1, "dropped": 1}),
])
@pytest.mark.parametrize("suffix", [".xyz", ".txt", ".csv"])
def test_text_formats(tmp_path, text, expect, suffix):
    (tmp_path / f"p{suffix}").write_text(text)
    cloud = read_cloud(tmp_path / f"p{suffix}")
    assert len(cloud) == expect["n"]
    if "intensity" in expect:
        np.testing.assert_array_equal(cloud.intensity, expect["intensity"])
    if "rgb" in expect:
        np.testing.assert_array_equal(cloud.rgb[0], expect["rgb"])
    assert cloud.dropped == expect.get("dropped", 0)


def test_npy_plain_and_structured(tmp_path):
    xyz = np.random.default_rng(5).uniform(0, 1, (100, 4))
    np.save(tmp_path / "plain.npy", xyz)
    cloud = read_cloud(tmp_path / "plain.npy")
    np.testing.assert_allclose(cloud.absolute(), xyz[:, :3], atol=1e-7)
    np.testing.assert_allclose(cloud.fields["col3"], xyz[:, 3])


# ---------------------------------------------------------------------- chunked reading
@pytest.mark.parametrize("suffix", [".ply", ".npy"])
def test_chunks_equal_whole(tmp_path, sample, suffix):
    path = write_cloud(tmp_path / f"c{suffix}", sample)
    reader = open_cloud(path)
    assert reader.streams
    chunks = list(reader.iter_chunks(128, xyz_only=True))
    assert [len(c) for c in chunks] == [128, 128, 128, 116]
    assert all(c.intensity is None and not c.fields for c in chunks)
    np.testing.assert_array_equal(np.concatenate([c.xyz for c in chunks]), read_cloud(path).xyz)


def test_ply_writer_streams_and_patches_count(tmp_path):
    rng = np.random.default_rng(6)
    parts = [rng.uniform(0, 1, (n, 3)) for n in (10, 0, 250)]
    with PlyWriter(tmp_path / "s.ply", extra={"instance": np.int32}) as w:
        for k, p in enumerate(parts):
            w.write(p, instance=np.full(len(p), k, dtype=np.int32))
    cloud = read_cloud(tmp_path / "s.ply")
    assert len(cloud) == 260
    np.testing.assert_array_equal(cloud.fields["instance"][:10], 0)


# ---------------------------------------------------------------------- bad input
def _binary_ply(n_header: int, n_data: int) -> bytes:
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n_header}\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n").encode()
    return head + np.zeros((n_data, 3), "<f4").tobytes()


@pytest.mark.parametrize("name, content, problem", [
    ("missing.ply", None, "no such file"),
    ("empty.ply", b"", "file is empty"),
    ("trunc.ply", _binary_ply(100, 40), "truncated"),
    ("nohdr.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n", "end_header"),
    ("noxyz.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float a\nend_header\n1\n", "x, y, z"),
    ("magic.ply", b"hello world\n", "not a PLY"),
    ("badfmt.ply", b"ply\nformat weird 1.0\nelement vertex 0\nend_header\n", "unknown PLY format"),
    ("short.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                  b"property float z\nend_header\n1 2 3\n", "truncated"),
    ("junk.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                 b"property float z\nend_header\n1 2 abc\n", "malformed"),
    ("trunc.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 10\nHEIGHT 1\n"
                  b"POINTS 10\nDATA binary\n" + bytes(12 * 4), "truncated"),
    ("notpcd.pcd", b"garbage here\n", "not a PCD"),
    ("kind.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA foo\n", "unknown PCD DATA"),
    ("bad.las", b"LASF" + bytes(50), "LAS"),
    ("bad.e57", b"not an e57 at all", "not an E57"),
    ("text.csv", b"1,2\n3,4\n", "at least x y z"),
    ("ragged.xyz", b"1 2 3\n4 5\n", "line 2"),
    ("word.xyz", b"1 2 3\n4 5 six\n", "line 2: not a number"),
    ("c.las.gz", b"xx", "unknown point-cloud format '.gz'"),
    ("binary.txt", bytes(range(256)) * 4, "binary content"),
    ("bad.npy", b"\x93NUMPY garbage", "npy"),
])
def test_bad_files_raise_one_clear_error(tmp_path, name, content, problem):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(CloudFormatError) as info:
        read_cloud(path)
    message = str(info.value)
    assert str(path) in message and problem.lower() in message.lower(), message
    assert "\n" not in message


def test_truncated_laz_is_reported(tmp_path, real):
    data = (real / "pine_tree.laz").read_bytes()
    (tmp_path / "cut.laz").write_bytes(data[: len(data) // 2])
    with pytest.raises(CloudFormatError, match="truncated|corrupt"):
        read_cloud(tmp_path / "cut.laz")


def test_cloud_without_finite_point(tmp_path):
    (tmp_path / "nan.xyz").write_text("nan nan nan\ninf 1 2\n")
    with pytest.raises(EmptyCloudError, match="no finite point"):
        read_cloud(tmp_path / "nan.xyz")


@pytest.mark.parametrize("name", ["pine_tree.laz", "pump_room.e57", "table_mug.pcd"])
def test_read_xyz_equals_read(real, name):
    reader = open_cloud(real / name)
    whole = reader.read()
    xyz = open_cloud(real / name).read_xyz(chunk_points=10_000)
    np.testing.assert_array_equal(xyz.xyz, whole.xyz)
    np.testing.assert_array_equal(xyz.origin, whole.origin)
    assert xyz.dropped == whole.dropped and xyz.intensity is None and not xyz.fields
