"""Window features a tile at a time: level 0 is the full-resolution integral's, larger windows read
snapped edges with exact sums, a window's features do not depend on its crop, and a tile's memory
is bounded however large the image."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.detection.hog import CHANNELS, channel_integrals, channels, grid_edges, grids_at
from slicetrack.detection.parts import PartLayout
from slicetrack.detection.tiles import LEVEL_SPAN, TILE, TileFeatures, plan_tiles, window_descriptors, window_levels
from test_hog import channel_images

LAYOUT = PartLayout()


def plant_slice(shape=(700, 900), seed=2) -> np.ndarray:
    """Rings, a long strip and noise."""
    rng = np.random.default_rng(seed)
    img = np.zeros(shape, np.uint8)
    for _ in range(12):
        r = rng.uniform(4, 120)
        cx, cy = rng.uniform(0, shape[1]), rng.uniform(0, shape[0])
        phi = rng.uniform(0, 2 * np.pi, int(20 * r))
        y, x = np.round(cy + r * np.sin(phi)).astype(int), np.round(cx + r * np.cos(phi)).astype(int)
        ok = (y >= 0) & (y < shape[0]) & (x >= 0) & (x < shape[1])
        img[y[ok], x[ok]] = rng.integers(80, 255)
    img[400:406, 20:880] = 170
    img[rng.integers(0, shape[0], 500), rng.integers(0, shape[1], 500)] = 60
    return img


def random_windows(rng, n, shape, sizes=(4, 700)) -> np.ndarray:
    w = np.exp(rng.uniform(*np.log(sizes), n))
    h = w * np.exp(rng.uniform(-1.5, 1.5, n))
    return np.stack([rng.uniform(-20, shape[1], n), rng.uniform(-20, shape[0], n), w, h], axis=1)


def test_levels_follow_the_span_of_the_part_grid():
    fw = np.array([[1, 1, 10, 10], [1, 1, 192, 50], [1, 1, 193, 50], [1, 1, 50, 700], [1, 1, 3000, 3000]], float)
    # the padded part grid spans 16 / 12 of the window: 192 px -> 256 px, the last of level 0
    assert window_levels(fw, LAYOUT).tolist() == [0, 0, 1, 2, 4]


def test_level_zero_is_the_full_integral():
    img = plant_slice()
    rng = np.random.default_rng(0)
    fw = random_windows(rng, 600, img.shape, sizes=(4, 150))
    fw = fw[window_levels(fw, LAYOUT) == 0]
    assert len(fw) > 300
    root, fine, patch = window_descriptors(channels(img), fw, LAYOUT, 15)
    integ = channel_integrals(img)
    ys, xs = grid_edges(fw, LAYOUT.root, shape=img.shape)
    np.testing.assert_allclose(root, grids_at(integ, ys, xs), rtol=1e-5, atol=1e-6)
    ys, xs = grid_edges(fw, LAYOUT.fine, shape=img.shape, pad=LAYOUT.max_shift)
    np.testing.assert_allclose(fine, grids_at(integ, ys, xs), rtol=1e-5, atol=1e-6)
    grey = np.zeros((img.shape[0] + 1, img.shape[1] + 1))
    grey[1:, 1:] = img.astype(float).cumsum(0).cumsum(1)
    ys, xs = grid_edges(fw, (15, 15), shape=img.shape)
    c = grey[ys[:, :, None], xs[:, None, :]]
    area = np.maximum(np.diff(ys, axis=1)[:, :, None] * np.diff(xs, axis=1)[:, None, :], 1)
    np.testing.assert_allclose(patch, (c[:, 1:, 1:] - c[:, :-1, 1:] - c[:, 1:, :-1] + c[:, :-1, :-1]) / area,
                               rtol=1e-6, atol=1e-4)


def test_larger_windows_are_exact_sums_over_snapped_edges():
    img = plant_slice()
    vals = channel_images(img)
    fw = np.array([[101.3, 57.8, 420.0, 330.5], [-40.0, 300.0, 860.0, 90.0]])
    levels = window_levels(fw, LAYOUT)
    assert levels.tolist() == [2, 3]
    root, _, patch = window_descriptors(channels(img), fw, LAYOUT, 15)
    for i, lev in enumerate(levels):
        ys, xs = grid_edges(fw[i:i + 1], LAYOUT.root, shape=img.shape)
        step = 1 << int(lev)
        ys = np.clip((ys + step // 2) // step * step, 0, img.shape[0])[0]
        xs = np.clip((xs + step // 2) // step * step, 0, img.shape[1])[0]
        assert (ys % step == 0).all() or ys.max() == img.shape[0]
        ref = np.zeros((*LAYOUT.root, CHANNELS))
        for r in range(LAYOUT.root[0]):
            for c in range(LAYOUT.root[1]):
                cell = vals[ys[r]:ys[r + 1], xs[c]:xs[c + 1]]
                ref[r, c] = cell.sum(axis=(0, 1)) / max(cell.shape[0] * cell.shape[1], 1)
        ref /= np.sqrt((ref ** 2).sum()) + 1e-6
        np.testing.assert_allclose(root[i], ref, rtol=1e-4, atol=1e-6)
    assert patch.max() <= 255 and patch.min() >= 0


def test_a_windows_features_do_not_depend_on_its_crop():
    img = plant_slice()
    fw = np.array([[301.0, 201.0, 40.0, 30.0], [251.5, 181.0, 230.0, 200.0], [221.0, 151.0, 300.0, 280.0]])
    whole = window_descriptors(channels(img), fw, LAYOUT, 15)
    x0, y0, x1, y1 = 117, 93, 640, 560          # holds every grid with its padding, at odd offsets
    crop = window_descriptors(channels(img[y0:y1, x0:x1]), fw, LAYOUT, 15, offset=(x0, y0))
    for a, b in zip(whole, crop):
        # the channels near the crop's border differ (the filters reach beyond it), so compare
        # the level-0 and larger windows far enough inside it: all three are
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_tiles_are_bounded_and_cover_every_window_once(seed):
    rng = np.random.default_rng(seed)
    img = plant_slice((1500, 1900), seed)
    fw = random_windows(rng, 3000, img.shape, sizes=(4, 2500))
    levels = window_levels(fw, LAYOUT)
    tiles = plan_tiles(fw, levels)
    idx = np.concatenate([i for _, i in tiles])
    assert np.array_equal(np.sort(idx), np.arange(len(fw)))
    ch = channels(img)
    biggest = 0
    for level, i in tiles:
        assert (levels[i] == level).all()
        t = TileFeatures(ch, fw[i], level, LAYOUT, 15)
        # kept lines: at most a tile and a span of its level's lines, whatever the windows
        assert len(t.rows) <= TILE + LEVEL_SPAN + 2 and len(t.cols) <= TILE + LEVEL_SPAN + 2
        biggest = max(biggest, t.nbytes)
        full, grey = ch.integrals((int(t.cols[0]), int(t.rows[0])))
        np.testing.assert_array_equal(t.hog, full[np.ix_(t.rows - t.rows[0], t.cols - t.cols[0])])
        np.testing.assert_array_equal(t.grey, grey[np.ix_(t.rows - t.rows[0], t.cols - t.cols[0])])
    assert biggest < 60 * 2**20
    # the whole image's integrals would be (1501 x 1901 x 10) float64 = 228 MB
    assert channel_integrals(img[:10]).shape[2] == CHANNELS


@pytest.mark.parametrize("level", [0, 1, 2, 3])
def test_compiled_edges_are_the_formula_snapped_half_up(level):
    rng = np.random.default_rng(level)
    H, W, ox, oy = 700, 900, 37, 11
    fw = np.c_[rng.uniform(-20, 900, 500), rng.uniform(-20, 700, 500), rng.uniform(3, 2000, 500),
               rng.uniform(3, 900, 500)].round()
    fw[::7, :2] += 0.5                                   # fractional corners, and ties at .5
    for (nr, nc), pad in (((6, 6), 0), ((12, 12), 2), ((7, 5), 1)):
        # the formula in numpy: floor(x0 + t w + 0.5) clipped to the crop, snapped half up
        tx, ty = np.arange(-pad, nc + pad + 1) / nc, np.arange(-pad, nr + pad + 1) / nr
        xs = np.clip(np.floor((fw[:, 0] - 1 - ox)[:, None] + tx[None, :] * fw[:, 2:3] + 0.5), 0, W).astype(np.int64)
        ys = np.clip(np.floor((fw[:, 1] - 1 - oy)[:, None] + ty[None, :] * fw[:, 3:4] + 0.5), 0, H).astype(np.int64)
        if level:
            half = 1 << (level - 1)
            ys = np.clip(((ys + oy + half) >> level << level) - oy, 0, H)
            xs = np.clip(((xs + ox + half) >> level << level) - ox, 0, W)
        got_y, got_x = grid_edges(fw, (nr, nc), shape=(H, W), pad=pad, offset=(ox, oy), level=level)
        assert np.array_equal(got_y, ys) and np.array_equal(got_x, xs)


def test_tiles_of_plans_on_grown_windows_a_chunk_at_a_time():
    """tiles_of grows the windows itself, a chunk at a time: the tiles of plan_tiles on the grown
    windows, each with its windows and their grown copies, whatever the chunk, from boxes or keys."""
    from slicetrack.detection.tiles import tiles_of
    from slicetrack.detection.windows import _window_keys, grow_windows, windows_of_keys

    rng = np.random.default_rng(4)
    img = plant_slice((600, 800), 4)
    w = np.floor(np.abs(random_windows(rng, 2500, img.shape, sizes=(4, 900)))) + 1    # whole pixels, as keys hold
    ch = channels(img)
    fw = grow_windows(w, 0.1)
    want = plan_tiles(fw, window_levels(fw, LAYOUT))
    keys = _window_keys(w)                          # sorted: the windows in key order
    w_sorted = windows_of_keys(keys)
    want_sorted = plan_tiles(grow_windows(w_sorted, 0.1), window_levels(grow_windows(w_sorted, 0.1), LAYOUT))
    for given, boxes, plan in ((w, w, want), (keys, w_sorted, want_sorted)):
        for chunk in (7, 1000, 1 << 16):
            got = list(tiles_of(ch, given, LAYOUT, 15, context=0.1, chunk=chunk))
            assert len(got) == len(plan) > 3
            for (level, idx), (i2, tw, tfw, tile) in zip(plan, got):
                np.testing.assert_array_equal(idx, i2)
                np.testing.assert_array_equal(tw, boxes[idx])
                np.testing.assert_array_equal(tfw, grow_windows(boxes[idx], 0.1))
                assert tile.level == level
