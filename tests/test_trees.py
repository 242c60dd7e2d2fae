"""The verifier's boosted trees: the flat-array predictor matches scikit-learn's, and round-trips."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.detection.trees import BoostedTrees
from slicetrack.errors import ParameterError


def test_flat_trees_predict_like_scikit_learn_and_survive_a_round_trip():
    from sklearn.ensemble import HistGradientBoostingClassifier

    rng = np.random.default_rng(0)
    X = rng.normal(size=(2000, 6))
    X[rng.random(X.shape) < 0.02] = np.nan                     # missing values take their learned side
    y = (np.nan_to_num(X[:, 0]) + 0.5 * np.nan_to_num(X[:, 1]) ** 2 > 0.6).astype(int)
    ours = BoostedTrees(max_iter=40, random_state=1).fit(X, y)
    ref = HistGradientBoostingClassifier(max_iter=40, max_leaf_nodes=31, learning_rate=0.1, class_weight="balanced",
                                         early_stopping=False, random_state=1).fit(X, y)
    Xt = rng.normal(size=(500, 6))
    Xt[rng.random(Xt.shape) < 0.05] = np.nan
    np.testing.assert_allclose(ours.predict_proba(Xt), ref.predict_proba(Xt)[:, 1], rtol=1e-9, atol=1e-12)
    assert ((ours.predict_proba(Xt) > 0.5) == (np.nan_to_num(Xt[:, 0]) + 0.5 * np.nan_to_num(Xt[:, 1]) ** 2 > 0.6)
            ).mean() > 0.9
    again = BoostedTrees.from_arrays(ours.get_params(), ours.get_arrays())
    np.testing.assert_array_equal(again.predict_proba(Xt), ours.predict_proba(Xt))
    with pytest.raises(ParameterError):
        again.predict_proba(Xt[:, :5])
    bad = ours.get_arrays()
    bad["left"] = bad["left"] + 10 ** 6
    with pytest.raises(ParameterError):
        BoostedTrees.from_arrays(ours.get_params(), bad)


@pytest.mark.parametrize("key", ["left", "right", "roots", "feature"])
def test_trees_with_a_negative_or_too_large_index_are_refused(key):
    # the compiled predictor reads nodes and features unchecked, so a bad index never reaches it
    rng = np.random.default_rng(3)
    X = rng.normal(size=(300, 4))
    trees = BoostedTrees(max_iter=5, random_state=0).fit(X, (X[:, 0] > 0).astype(int))
    for shift in (-(10 ** 6), 10 ** 6):
        bad = trees.get_arrays()
        inner = np.flatnonzero(~bad["leaf"]) if key != "roots" else np.arange(len(bad["roots"]))
        bad[key] = bad[key].copy()
        bad[key][inner[0]] += shift
        with pytest.raises(ParameterError, match="inconsistent"):
            BoostedTrees.from_arrays(trees.get_params(), bad)
