"""Scanning windows: the faithful exhaustive scan and the region-restricted one."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.detection.windows import (FAITHFUL_WINDOWS, WindowParams, candidate_regions, edge_support,
                                          occupancy_integral, scan_windows, window_counts)
from slicetrack.errors import ParameterError
from slicetrack.geometry.boxes import iou_matrix


def ring(img, cx, cy, r):
    phi = np.linspace(0, 2 * np.pi, int(8 * r) + 8)
    img[np.round(cy + r * np.sin(phi)).astype(int), np.round(cx + r * np.cos(phi)).astype(int)] = 200
    return (cx - r + 1, cy - r + 1, 2 * r + 1, 2 * r + 1)


def test_region_windows_cover_each_ingredient_and_skip_empty_space():
    img = np.zeros((400, 600), np.uint8)
    truths = [ring(img, 100, 100, 3), ring(img, 300, 200, 12), ring(img, 500, 80, 40)]
    img[300:303, 50:450] = 200                              # a strip
    truths.append((51, 301, 400, 3))
    windows = scan_windows(img, WindowParams())
    best = iou_matrix(np.asarray(truths, float), windows).max(axis=1)
    assert (best >= 0.75).all(), best
    counts = window_counts(occupancy_integral(img), windows)
    assert (counts >= 3).all()
    # far fewer windows than the exhaustive scan of the same (square) sizes
    square = dict(min_size=5, max_size=400, aspects=(1.0,))
    regions = scan_windows(img, WindowParams(**square))
    exhaustive = scan_windows(img, WindowParams(mode="exhaustive", min_occupied=0, **square))
    assert len(regions) < len(exhaustive) / 20


def test_exhaustive_scan_is_the_papers():
    img = np.zeros((120, 160), np.uint8)
    windows = scan_windows(img, FAITHFUL_WINDOWS)
    assert (windows[:, 2] == windows[:, 3]).all() and windows[:, 2].min() == 40
    sizes = sorted(set(windows[:, 2]))
    assert sizes[:3] == [40, 48, 58]                        # 40 * 1.2^k, rounded
    assert (windows[:, 0] >= 1).all() and (windows[:, 0] + windows[:, 2] - 1 <= 160).all()
    w40 = windows[windows[:, 2] == 40]
    assert set(np.diff(np.unique(w40[:, 0]))) == {2.0}     # 5 % of 40 px


def test_candidate_regions_link_nearby_pixels():
    img = np.zeros((50, 50), np.uint8)
    img[10, 10] = img[10, 12] = img[10, 13] = 1
    img[40, 40] = img[40, 41] = img[41, 40] = 1
    regions = candidate_regions(img, link=3)
    assert len(regions) == 2
    assert sorted(map(tuple, regions.tolist())) == [(10, 10, 14, 11), (40, 40, 42, 42)]


def test_bad_window_parameters():
    with pytest.raises(ParameterError):
        WindowParams(scale_step=1.0)
    with pytest.raises(ParameterError):
        WindowParams(shift=0)
    with pytest.raises(ParameterError):
        WindowParams(min_size=10, max_size=5)


def test_edge_support_keeps_tight_windows_only():
    from slicetrack.detection.windows import edge_support

    img = np.zeros((100, 100), np.uint8)
    box = ring(img, 50, 50, 10)
    occ = occupancy_integral(img)
    windows = np.array([box, (box[0] + 2, box[1] + 1, box[2], box[3]),      # tight, slightly off
                        (box[0] - 15, box[1] - 15, box[2] + 30, box[3] + 30),  # loose: empty margins
                        (45, 45, 8, 8)])                                      # inside the ring: empty
    np.testing.assert_array_equal(edge_support(occ, windows), [True, True, False, False])


def test_snapping_shrinks_windows_to_the_occupied_extent():
    from slicetrack.detection.windows import snap_windows

    img = np.zeros((60, 80), np.uint8)
    img[10:14, 20:31] = 1
    img[40, 70] = 1
    integ = occupancy_integral(img)
    wins = np.array([[15, 5, 30, 20],     # holds the block only
                     [1, 1, 80, 60],      # holds both
                     [50, 1, 10, 10]],    # empty
                    float)
    snapped, keep = snap_windows(integ, wins)
    assert keep.tolist() == [True, True, False]
    np.testing.assert_array_equal(snapped, [[21, 11, 11, 4], [21, 11, 51, 31]])
    # the same on a crop given its offset
    crop_int = occupancy_integral(img[5:50, 10:79])
    again, _ = snap_windows(crop_int, wins[:1], offset=(10, 5))
    np.testing.assert_array_equal(again, snapped[:1])


def test_a_strip_broken_by_occlusion_and_strips_in_a_rack_are_each_covered():
    rng = np.random.default_rng(1)
    img = np.zeros((200, 900), np.uint8)
    truths = []
    for k, y in enumerate((40, 62, 84)):              # three pipes in a rack, 22 px apart
        xs = rng.choice(np.arange(50, 850), 60, replace=False)   # 60 points over 800 px: gaps of 40 px
        img[y, xs] = 150
        img[y + 14, rng.choice(np.arange(50, 850), 30, replace=False)] = 150   # the far wall, sparser
        img[y, [50, 849]] = img[y + 14, [50, 849]] = 150
        truths.append((51, y + 1, 800, 15))
    windows = scan_windows(img, WindowParams())
    best = iou_matrix(np.asarray(truths, float), windows).max(axis=1)
    assert (best >= 0.8).all(), best
    # without the wide links and snapping (windows only inside groups of pixels 3 px apart) they are not
    plain = scan_windows(img, WindowParams(link=3, links=(), snap=False))
    assert not len(plain) or (iou_matrix(np.asarray(truths, float), plain).max(axis=1) < 0.5).all()


def test_windows_placed_in_batches_are_those_placed_at_once(monkeypatch):
    """Placement runs a batch of jobs at a time, snapping and deduplicating each before the next
    (memory follows the distinct windows, not the millions placed): the windows are the same."""
    import slicetrack.detection.windows as W

    img = np.zeros((200, 300), np.uint8)
    ring(img, 60, 60, 20)
    ring(img, 200, 80, 6)
    img[150:153, 10:290] = 200                      # a long strip: many windows snap onto it
    at_once_stats, batched_stats = {}, {}
    monkeypatch.setattr(W, "PLACE_BATCH", 1 << 40)
    at_once = list(W.region_windows(img, WindowParams(), stats=at_once_stats))
    monkeypatch.setattr(W, "PLACE_BATCH", 500)
    assert len(W._job_batches(np.array([[0, 0, 300, 200, 5, 5, 0.25]] * 3), 500)) == 3
    batched = list(W.region_windows(img, WindowParams(), stats=batched_stats))
    assert [c for c, _ in at_once] == [c for c, _ in batched]
    for (_, a), (_, b) in zip(at_once, batched):
        np.testing.assert_array_equal(a, b)
    assert at_once_stats == batched_stats and at_once_stats["placed"] > 4 * sum(len(w) for _, w in at_once)


def _counts_in_numpy(integral, w):
    """window_counts written out in numpy: corners floored, sizes rounded half to even, clipped."""
    x0 = np.clip(np.floor(w[:, 0] - 1).astype(np.int64), 0, integral.shape[1] - 1)
    y0 = np.clip(np.floor(w[:, 1] - 1).astype(np.int64), 0, integral.shape[0] - 1)
    x1 = np.clip(x0 + np.round(w[:, 2]).astype(np.int64), 0, integral.shape[1] - 1)
    y1 = np.clip(y0 + np.round(w[:, 3]).astype(np.int64), 0, integral.shape[0] - 1)
    return integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]


def _random_windows(seed, n=20000, shape=(300, 400)):
    rng = np.random.default_rng(seed)
    w = np.column_stack([rng.integers(-5, shape[1] + 5, n), rng.integers(-5, shape[0] + 5, n),
                         rng.integers(1, 90, n), rng.integers(1, 90, n)]).astype(float)
    w[: n // 4] += rng.choice([0.25, 0.5, 0.75], size=(n // 4, 4))        # fractional, and .5 ties
    return w


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_occupancy_tests_are_the_array_formulas(seed):
    """window_counts, the occupied share and the four edge bands, compiled: the same counts and the
    same decisions as the formulas in numpy, fractional windows and windows past the border too."""
    from slicetrack.detection.windows import _from_keys, _key_counts, _window_keys, occupied_windows

    rng = np.random.default_rng(seed)
    img = (rng.random((300, 400)) < 0.03).astype(np.uint8) * 200
    img[120:124, 30:380] = 90
    occ = occupancy_integral(img)
    w = _random_windows(seed)
    counts = window_counts(occ, w)
    assert counts.dtype == occ.dtype
    np.testing.assert_array_equal(counts, _counts_in_numpy(occ, w))
    share = counts / (w[:, 2] * w[:, 3])
    inside = (share >= 0.01) & (share <= 0.4)

    def band_count(x, y, ww, hh):
        return _counts_in_numpy(occ, np.stack([x, y, ww, hh], axis=1)) > 0

    x, y, ww, hh = w.T
    bw, bh = np.maximum(1, np.round(ww * 0.25)), np.maximum(1, np.round(hh * 0.25))
    edges = (band_count(x, y, bw, hh) & band_count(x + ww - bw, y, bw, hh) & band_count(x, y, ww, bh)
             & band_count(x, y + hh - bh, ww, bh))
    level = occupied_windows(occ, w, share=(0.01, 0.4), edges=True)
    np.testing.assert_array_equal(level >= 1, inside)
    np.testing.assert_array_equal(level == 2, inside & edges)
    assert 0 < (level == 2).sum() < (level >= 1).sum() < len(w)          # each test decides some
    np.testing.assert_array_equal(occupied_windows(occ, w, share=(0.01, 0.4)), inside.astype(np.uint8))
    np.testing.assert_array_equal(edge_support(occ, w), edges)
    # counted from packed keys without making the windows
    whole = np.abs(np.floor(w[:500]))
    keys = _window_keys(whole)
    np.testing.assert_array_equal(_key_counts(occ, keys), window_counts(occ, _from_keys(keys)))


def test_region_windows_are_made_one_crop_at_a_time():
    """A generator: the windows of one crop are made when asked for (the same as all at once)."""
    import types

    from slicetrack.detection.windows import region_windows

    img = np.zeros((300, 600), np.uint8)
    ring(img, 60, 60, 20)
    ring(img, 450, 200, 30)
    gen = region_windows(img, WindowParams())
    assert isinstance(gen, types.GeneratorType)
    stats: dict = {}
    crops = list(region_windows(img, WindowParams(), stats=stats))
    assert len(crops) == 2 and stats["placed"] >= sum(len(w) for _, w in crops)
    np.testing.assert_array_equal(np.concatenate([w for _, w in crops]), np.concatenate([w for _, w in gen]))


def test_region_windows_as_keys_are_the_windows():
    """keys=True hands the same windows over as packed keys (8 bytes a window), with the same
    crops; the occupancy tests give the same levels on keys as on boxes, and the crop found from
    the keys is feature_crop's."""
    from slicetrack.detection.windows import _key_crop, feature_crop, occupied_windows, region_windows, \
        windows_of_keys

    img = np.zeros((300, 600), np.uint8)
    ring(img, 60, 60, 20)
    ring(img, 450, 200, 30)
    img[250:253, 20:580] = 120
    occ = occupancy_integral(img)
    for params in (WindowParams(), FAITHFUL_WINDOWS):
        boxes = list(region_windows(img, params))
        keys = list(region_windows(img, params, keys=True))
        assert len(boxes) == len(keys) >= 1
        for (crop_b, b), (crop_k, k) in zip(boxes, keys):
            assert crop_b == crop_k and k.dtype == np.int64 and k.ndim == 1
            np.testing.assert_array_equal(windows_of_keys(k), b)
            for edges in (False, True):
                np.testing.assert_array_equal(occupied_windows(occ, k, share=(0.02, 0.6), edges=edges),
                                              occupied_windows(occ, b, share=(0.02, 0.6), edges=edges))
            for pad in (0.0, 0.1 + 1 / 3):
                assert _key_crop(k, img.shape, pad=pad) == feature_crop(b, img.shape, pad=pad)


def test_region_windows_read_the_callers_occupancy_integral_only_of_the_same_occupancy():
    """The cascade hands its occupancy integral over (the windows are placed on the same one
    without cleaning): the same windows; with cleaning the windows' own integral is made, whatever
    is handed over."""
    from slicetrack.detection.windows import region_windows

    img = np.zeros((300, 600), np.uint8)
    ring(img, 60, 60, 20)
    ring(img, 450, 200, 30)
    img[250:253, 20:580] = 120
    img[10, 300] = img[290, 590] = 90                    # isolated points: cleaning drops them
    occ = occupancy_integral(img)
    wrong = np.zeros_like(occ)
    for params in (WindowParams(), WindowParams(clean=1)):
        own = [(c, k.copy()) for c, k in region_windows(img, params, keys=True)]
        given = [(c, k.copy()) for c, k in region_windows(img, params, keys=True, occupancy=occ)]
        assert len(own) == len(given) >= 2
        for (ca, a), (cb, b) in zip(own, given):
            assert ca == cb
            np.testing.assert_array_equal(a, b)
    assert list(region_windows(img, WindowParams(), keys=True, occupancy=wrong)) == []   # it is read
    cleaned = [k for _, k in region_windows(img, WindowParams(clean=1), keys=True, occupancy=wrong)]
    assert sum(len(k) for k in cleaned) > 0                                              # it is not


def test_the_narrow_side_test_of_packed_keys_is_the_numpy_formula():
    """``_keys_at_least`` (one compiled pass) keeps the windows the shifts and masks of the whole key
    array kept."""
    from slicetrack.detection.windows import _keys_at_least, _window_keys

    rng = np.random.default_rng(5)
    wins = np.c_[rng.integers(1, 2000, (5000, 2)), rng.integers(1, 300, (5000, 2))].astype(np.float64)
    keys = _window_keys(wins)
    side = (1 << 16) - 1
    for thr in (1, 3, 4.5, 40, 299, 300):
        expected = np.minimum((keys >> 16) & side, keys & side) >= thr
        np.testing.assert_array_equal(_keys_at_least(keys, thr), expected)
    assert _keys_at_least(np.zeros(0, np.int64), 3).shape == (0,)


def _floor_slice(seed: int = 3) -> tuple[np.ndarray, list[tuple[int, int, int, int]]]:
    """A 500 x 700 slice: a floor (a speckle of 40 % of its pixels, a shadow cut out of it) on the
    left, and beside it a pipe's ring, a 60 px wide strip (a large pipe cut near its top) and a
    rack of thin strips 10 px apart."""
    rng = np.random.default_rng(seed)
    img = np.zeros((500, 700), np.uint8)
    floor = rng.random((480, 380)) < 0.4
    floor[200:260, 150:400] = False                      # a pipe's shadow on the floor
    img[10:490, 10:390][floor] = 150
    truths = [ring(img, 560, 80, 25)]
    img[200:260, 430:690] = 90
    truths.append((431, 201, 260, 60))
    for y in range(330, 480, 10):
        img[y:y + 2, 430:690] = 60
    return img, truths


def test_plane_interior_is_a_floors_inside_and_never_a_ring_or_a_strip():
    from slicetrack.detection.windows import plane_interior

    img, _ = _floor_slice()
    mask = (img > 0).astype(np.uint8)
    inside = plane_interior(mask, side=150, share=0.7)
    assert inside.dtype == bool and inside.shape == img.shape
    assert not inside[:, 400:].any()                     # the ring, the wide strip, the rack
    assert not inside[mask == 0].any()                   # occupied pixels only
    floor = mask[10:490, 10:390] > 0
    share = inside[10:490, 10:390][floor].mean()
    assert 0.6 < share < 0.95, share                     # most of it; a band along its edges stays
    # a band of side * (share - 0.5) px along its edges and its shadow's
    assert not inside[10:490, 10:35].any() and not inside[195:265, 230:390].any()
    assert inside[100:150, 100:300][floor[90:140, 90:290]].all()
    # nothing inside a slice without a surface (most slices): no work and no mask
    only = img.copy()
    only[:, :400] = 0
    assert plane_interior((only > 0).astype(np.uint8), side=150, share=0.7) is None
    assert plane_interior(np.zeros((100, 100), np.uint8), side=150) is None


def test_windows_skip_a_floors_interior_and_keep_every_ingredient_beside_it():
    from slicetrack.detection.windows import region_windows

    img, truths = _floor_slice()
    plain, plane = WindowParams(), WindowParams(plane=150)
    off = np.concatenate([k for _, k in region_windows(img, plain, keys=True)])
    on = np.concatenate([k for _, k in region_windows(img, plane, keys=True)])
    assert len(on) < len(off) / 2, (len(on), len(off))
    from slicetrack.detection.windows import windows_of_keys
    best = iou_matrix(np.asarray(truths, float), windows_of_keys(on)).max(axis=1)
    assert (best >= 0.9).all(), best
    # without a surface the windows are those of the plain placement, crop by crop
    only = img.copy()
    only[:, :400] = 0
    a = [(c, k.copy()) for c, k in region_windows(only, plain, keys=True)]
    b = [(c, k.copy()) for c, k in region_windows(only, plane, keys=True, occupancy=occupancy_integral(only))]
    assert len(a) == len(b) >= 1
    for (ca, ka), (cb, kb) in zip(a, b):
        assert ca == cb
        np.testing.assert_array_equal(ka, kb)
    with pytest.raises(ParameterError):
        WindowParams(plane=-1)
    with pytest.raises(ParameterError):
        WindowParams(plane=150, plane_share=0.5)
