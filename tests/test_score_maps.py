"""Score maps onto one threshold, size bands, and the verifier's per band thresholds."""
import numpy as np
import pytest

from slicetrack.detection.cascade import Thresholds
from slicetrack.detection.score_maps import onto_threshold, size_bands
from slicetrack.errors import ParameterError


def test_a_stage_threshold_lands_on_the_final_one_and_the_order_is_kept():
    p = np.array([0.0, 0.2, 0.5, 0.8, 0.9, 1.0, -np.inf])
    out = onto_threshold(p, 0.8, 0.96)
    assert out[0] == 0.0 and out[5] == 1.0 and np.isneginf(out[6])
    assert out[3] == pytest.approx(0.96)
    assert np.all(np.diff(out[:6]) > 0)
    # per value thresholds: each value is cut where its own band was calibrated
    t = np.array([0.5, 0.9])
    both = onto_threshold(np.array([0.6, 0.6]), t, 0.96)
    assert both[0] > 0.96 > both[1]
    # edge thresholds do not divide by zero
    np.testing.assert_allclose(onto_threshold(np.array([0.0, 0.5]), 0.0, 0.9), [0.9, 0.95])
    np.testing.assert_allclose(onto_threshold(np.array([0.5, 1.0]), 1.0, 0.9), [0.45, 1.0])


def test_boxes_fall_in_bands_by_their_longest_side():
    boxes = np.array([[0, 0, 4, 9], [0, 0, 10, 3], [0, 0, 29, 29], [0, 0, 5, 300]], float)
    assert size_bands(boxes, (10.0, 30.0, 100.0)).tolist() == [0, 1, 1, 3]
    assert size_bands(boxes, ()).tolist() == [0, 0, 0, 0]


def test_band_thresholds_must_match_their_edges():
    t = Thresholds(verifier=0.9, bands=[10, 30], verifier_bands=[0.8, 0.9, 0.95])
    assert t.bands == (10.0, 30.0) and t.verifier_bands == (0.8, 0.9, 0.95)
    with pytest.raises(ParameterError, match="3 verifier thresholds"):
        Thresholds(bands=(10, 30), verifier_bands=(0.9,))
    with pytest.raises(ParameterError, match="increasing"):
        Thresholds(bands=(30, 10), verifier_bands=(0.9, 0.9, 0.9))
