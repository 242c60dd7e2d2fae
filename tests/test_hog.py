"""The HOG-like channels: integrals of any box at any rows, and window grids against plain sums."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.detection.hog import CHANNELS, channel_integrals, channels, grid_edges, grids_at


@pytest.fixture
def image() -> np.ndarray:
    rng = np.random.default_rng(4)
    img = np.zeros((90, 130), np.uint8)
    phi = rng.uniform(0, 2 * np.pi, 300)
    img[np.round(45 + 20 * np.sin(phi)).astype(int), np.round(60 + 20 * np.cos(phi)).astype(int)] = 200
    img[70, 5:125] = 150
    img[rng.integers(0, 90, 60), rng.integers(0, 130, 60)] = 90
    return img


def channel_images(image: np.ndarray) -> np.ndarray:
    """(h, w, CHANNELS) float64 per-pixel channel values, straight from their definition."""
    ch = channels(image)
    out = np.zeros(ch.shape + (CHANNELS,))
    ii, jj = np.indices(ch.shape)
    k0 = ch.bin.astype(int)
    m, f = ch.magnitude.astype(np.float64), ch.fraction.astype(np.float64)
    np.add.at(out, (ii, jj, k0), m * (1 - f))
    np.add.at(out, (ii, jj, (k0 + 1) % (CHANNELS - 1)), m * f)
    out[..., CHANNELS - 1] = ch.grey
    return out


def test_integral_is_the_running_sum_of_the_channels(image):
    integ = channel_integrals(image)
    ref = np.zeros((image.shape[0] + 1, image.shape[1] + 1, CHANNELS))
    ref[1:, 1:] = channel_images(image).cumsum(axis=0).cumsum(axis=1)
    np.testing.assert_allclose(integ, ref, rtol=1e-5, atol=1e-4)


def test_integrals_at_some_lines_are_those_of_the_full_integral(image):
    ch = channels(image)
    full, grey = ch.integrals()
    assert full.shape == (91, 131, CHANNELS)
    np.testing.assert_array_equal(grey[1:, 1:], image.astype(float).cumsum(0).cumsum(1))
    rows, cols = np.array([0, 1, 7, 40, 90]), np.array([0, 3, 130])
    hog, g = ch.integrals(rows=rows, cols=cols)
    np.testing.assert_array_equal(hog, full[np.ix_(rows, cols)])        # bit for bit
    np.testing.assert_array_equal(g, grey[np.ix_(rows, cols)])
    # from another origin: the same rectangle sums
    sub, _ = ch.integrals((10, 20))
    assert sub.shape == (71, 121, CHANNELS)
    np.testing.assert_allclose(sub[60, 90], full[80, 100] - full[20, 100] - full[80, 10] + full[20, 10], rtol=1e-9)
    np.testing.assert_array_equal(ch.integrals((10, 20), rows=np.array([0, 5, 60]))[0], sub[[0, 5, 60]])
    for bad in (np.array([3, 2]), np.array([1, 4]), np.array([0, 91])):
        with pytest.raises(ValueError):
            ch.integrals(rows=bad)


def test_window_grids_are_normalised_cell_means(image):
    windows = np.array([[30, 15, 61, 61], [5, 60, 120, 21], [100, 2, 9, 5]], float)
    ys, xs = grid_edges(windows, (6, 6), shape=image.shape, pad=1)
    grids = grids_at(channel_integrals(image), ys, xs)
    vals = channel_images(image)
    for i in range(len(windows)):
        ref = np.zeros((8, 8, CHANNELS))
        for r in range(8):
            for c in range(8):
                cell = vals[ys[i, r]:ys[i, r + 1], xs[i, c]:xs[i, c + 1]]
                ref[r, c] = cell.sum(axis=(0, 1)) / max(cell.shape[0] * cell.shape[1], 1)
        ref /= np.sqrt((ref ** 2).sum()) + 1e-6
        np.testing.assert_allclose(grids[i], ref, rtol=1e-4, atol=1e-6)
    # areas from other pixel positions than the lookups: the same cells, halved areas, same grid
    # (each window's grid is normalised by its own energy)
    np.testing.assert_allclose(grids_at(channel_integrals(image), ys, xs, ys, xs * 2 - xs[:, :1]), grids, rtol=1e-5)


def test_window_grids_refuse_edges_outside_the_integral(image):
    # the compiled gather reads without bounds checks, so a bad lookup is refused before it
    integ = channel_integrals(image)
    ys, xs = grid_edges(np.array([[30, 15, 61, 61]], float), (6, 6), shape=image.shape)
    for bad_ys, bad_xs in ((ys - ys.min() - 1, xs), (ys, xs + integ.shape[1])):
        with pytest.raises(ValueError, match="outside the integral"):
            grids_at(integ, bad_ys, bad_xs)
