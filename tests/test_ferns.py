"""The fern ensemble: resampling, posterior counting, separation of rings from strips, model files."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from slicetrack.detection.ferns import FernEnsemble
from slicetrack.detection.hog import channels
from slicetrack.detection.model_files import read_part, write_part
from slicetrack.detection.parts import PartLayout
from slicetrack.detection.tiles import window_descriptors
from slicetrack.errors import ModelError


def patch_grid(img, windows, size=15):
    return window_descriptors(channels(img), windows, PartLayout(), size)[2]


def test_patch_grid_is_area_resampling():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (90, 120)).astype(np.uint8)
    got = patch_grid(img, np.array([[1, 1, 120, 90], [31, 16, 45, 30]]), size=15)
    np.testing.assert_allclose(got[0], cv2.resize(img, (15, 15), interpolation=cv2.INTER_AREA), atol=0.6)
    np.testing.assert_allclose(got[1], cv2.resize(img[15:45, 30:75], (15, 15), interpolation=cv2.INTER_AREA),
                               atol=0.6)


def test_posteriors_count_correctly():
    f = FernEnsemble(n_ferns=1, n_comparisons=1, patch_size=2, random_state=0)
    bright_left = np.array([[[9, 0], [9, 0]]] * 3, np.float32)
    bright_right = np.array([[[0, 9], [0, 9]]] * 2, np.float32)
    f.fit(np.concatenate([bright_left, bright_right]), np.array([1, 1, 1, 0, 0]))
    comp = f.comparisons_[0, 0]
    # whatever pair was drawn, one code collects the three positives and the other the two negatives,
    # unless the comparison is vertical (same column): then both share code 0
    if comp[1] != comp[3]:
        p = f.predict_proba(np.concatenate([bright_left[:1], bright_right[:1]]))
        np.testing.assert_allclose(p, [1.0, 0.0])
    else:
        np.testing.assert_allclose(f.predict_proba(bright_left[:1]), [3 / 5])
    assert f.positives_.sum() == 3 and f.negatives_.sum() == 2
    unseen = FernEnsemble(n_ferns=2, n_comparisons=3).fit(np.zeros((1, 15, 15)), np.array([1]))
    assert (unseen.posteriors(np.arange(225, dtype=np.float32).reshape(1, 15, 15)) <= 1).all()


def _ring(size, r, rng):
    img = np.zeros((size, size), np.uint8)
    phi = rng.uniform(0, 2 * np.pi, 200)
    c = (size - 1) / 2 + rng.normal(0, 0.5, 2)
    img[np.clip(np.round(c[1] + r * np.sin(phi)), 0, size - 1).astype(int),
        np.clip(np.round(c[0] + r * np.cos(phi)), 0, size - 1).astype(int)] = 200
    return img


def _strip(size, rng):
    img = np.zeros((size, size), np.uint8)
    a = rng.uniform(0, np.pi)
    t = np.linspace(-size, size, 400)
    x, y = (size - 1) / 2 + t * np.cos(a), (size - 1) / 2 + t * np.sin(a)
    ok = (x >= 0) & (x < size) & (y >= 0) & (y < size)
    img[y[ok].astype(int), x[ok].astype(int)] = 200
    return img


def test_rings_score_above_strips_and_save_load_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    pos = [_ring(30, 13, rng) for _ in range(300)]
    neg = [_strip(30, rng) for _ in range(300)]
    windows = np.array([[1, 1, 30, 30]])
    patches = np.concatenate([patch_grid(p, windows) for p in pos + neg])
    labels = np.r_[np.ones(300), np.zeros(300)]
    f = FernEnsemble(random_state=3).fit(patches[::2], labels[::2])
    held = f.predict_proba(patches[1::2])
    lab = labels[1::2].astype(bool)
    assert held[lab].mean() > 0.7 and held[~lab].mean() < 0.3
    write_part(tmp_path / "ferns", kind="ferns", version=1, params=f.get_params(), arrays=f.get_arrays())
    doc, arrays = read_part(tmp_path / "ferns", kind="ferns", version=1)
    g = FernEnsemble.from_arrays(doc["params"], arrays)
    np.testing.assert_array_equal(g.predict_proba(patches), f.predict_proba(patches))


def test_model_part_errors(tmp_path):
    f = FernEnsemble().fit(np.zeros((2, 15, 15)), np.array([0, 1]))
    write_part(tmp_path / "m", kind="ferns", version=1, params=f.get_params(), arrays=f.get_arrays())
    with pytest.raises(ModelError, match="format version 1"):
        read_part(tmp_path / "m", kind="ferns", version=2)
    with pytest.raises(ModelError, match="expected 'detector'"):
        read_part(tmp_path / "m", kind="detector", version=1)
    (tmp_path / "m" / "arrays.npz").write_bytes(b"garbage")
    with pytest.raises(ModelError, match="corrupt"):
        read_part(tmp_path / "m", kind="ferns", version=1)
    (tmp_path / "m" / "arrays.npz").unlink()
    with pytest.raises(ModelError, match="no such file"):
        read_part(tmp_path / "m", kind="ferns", version=1)
