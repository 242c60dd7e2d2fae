"""Compiled gathers of a cloud's points (``slicetrack.detection.gathered``)."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.detection.gathered import gather64, gathered_mean


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("index_dtype", [np.int32, np.int64])
def test_gather64_and_its_mean_are_numpys_bit_for_bit(dtype, index_dtype):
    rng = np.random.default_rng(2)
    xyz = (rng.normal(size=(200_000, 3)) * [40, 30, 10] + [1e3, -2e3, 5]).astype(dtype)
    idx = np.sort(rng.choice(len(xyz), 120_000, replace=False)).astype(index_dtype)
    expected = np.asarray(xyz[idx], dtype=np.float64)
    got = gather64(xyz, idx)
    assert got.dtype == np.float64 and got.shape == (len(idx), 3) and got.flags.c_contiguous
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(gathered_mean(xyz, idx), expected.mean(axis=0))
    np.testing.assert_array_equal(gathered_mean(xyz, idx[::-1]), expected[::-1].mean(axis=0))


def test_an_index_outside_the_cloud_is_refused_and_nothing_gives_empty_results():
    xyz = np.zeros((10, 3), np.float32)
    for bad in ([3, 10], [-1, 2]):
        with pytest.raises(IndexError):
            gather64(xyz, np.array(bad))
        with pytest.raises(IndexError):
            gathered_mean(xyz, np.array(bad))
    assert gather64(xyz, np.zeros(0, np.int64)).shape == (0, 3)
    assert np.isnan(gathered_mean(xyz, np.zeros(0, np.int64))).all()


def test_a_mask_is_refused_and_a_strided_cloud_is_read_as_it_is():
    rng = np.random.default_rng(3)
    wide = rng.normal(size=(1000, 6))
    xyz = wide[:, ::2]                                   # a strided view: read through, not copied
    assert not xyz.flags.c_contiguous
    idx = np.array([5, 0, 999, 5])
    np.testing.assert_array_equal(gather64(xyz, idx), np.asarray(xyz[idx], dtype=np.float64))
    np.testing.assert_array_equal(gathered_mean(xyz, idx), np.asarray(xyz[idx], dtype=np.float64).mean(axis=0))
    with pytest.raises(TypeError):
        gather64(xyz, np.zeros(1000, bool))
    with pytest.raises(TypeError):
        gather64(xyz, np.array([1.0, 2.0]))
    with pytest.raises(ValueError):
        gather64(xyz[:, :2], idx)
