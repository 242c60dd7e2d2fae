"""Gradient-boosted decision trees stored as plain arrays (the verifier stage of the cascade).

Fitted by scikit-learn's ``HistGradientBoostingClassifier``; its trees are then copied into flat
arrays (feature, threshold, children, leaf values) and predicted by a compiled loop, so a model file
holds numbers only (never a pickle) and loading needs no private scikit-learn API.
"""

from __future__ import annotations

import numba
import numpy as np

from slicetrack.errors import ParameterError

__all__ = ["BoostedTrees"]


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _raw(X, feature, threshold, left, right, leaf, value, missing_left, roots, baseline):
    """(n,) baseline plus the leaf values the rows of ``X`` reach, tree by tree. Node and feature
    indices are read as unsigned (no wrap-around test on each step down: 1.5x faster), so they
    must be in range (:meth:`BoostedTrees.from_arrays` checks them)."""
    n = X.shape[0]
    out = np.full(n, baseline)
    for i in range(n):
        acc = 0.0
        for t in range(roots.shape[0]):
            node = np.uintp(roots[t])
            while not leaf[node]:
                x = X[i, np.uintp(feature[node])]
                if np.isnan(x):
                    go_left = missing_left[node]
                else:
                    go_left = x <= threshold[node]
                node = np.uintp(left[node] if go_left else right[node])
            acc += value[node]
        out[i] += acc
    return out


class BoostedTrees:
    """A binary gradient-boosted tree classifier (scikit-learn style).

    Parameters
    ----------
    max_iter : int
        Boosting rounds (trees).
    max_leaf_nodes : int
    learning_rate : float
    random_state : int

    Attributes
    ----------
    n_features_ : int
    arrays_ : dict of str to ndarray
        The trees: ``feature, threshold, left, right, leaf, value, missing_left`` per node (child
        indices global), ``roots`` (first node of each tree) and ``baseline``.
    """

    def __init__(self, *, max_iter: int = 200, max_leaf_nodes: int = 31, learning_rate: float = 0.1,
                 random_state: int = 0) -> None:
        self.max_iter = max_iter
        self.max_leaf_nodes = max_leaf_nodes
        self.learning_rate = learning_rate
        self.random_state = random_state

    def fit(self, X: np.ndarray, y: np.ndarray) -> "BoostedTrees":
        """Fit on features (n, d) and labels (n,) in {0, 1} (classes balanced by weight)."""
        from sklearn.ensemble import HistGradientBoostingClassifier

        y = np.asarray(y).astype(int)
        if len(set(y.tolist())) != 2:
            raise ParameterError("the verifier needs positive and negative windows")
        clf = HistGradientBoostingClassifier(max_iter=self.max_iter, max_leaf_nodes=self.max_leaf_nodes,
                                             learning_rate=self.learning_rate, class_weight="balanced",
                                             early_stopping=False, random_state=self.random_state)
        clf.fit(np.asarray(X, np.float64), y)
        cols = {k: [] for k in ("feature", "threshold", "left", "right", "leaf", "value", "missing_left")}
        roots, offset = [], 0
        for (pred,) in clf._predictors:          # one tree per round for a binary problem
            nodes = pred.nodes
            if nodes["is_categorical"].any():
                raise ParameterError("categorical splits are not supported")
            roots.append(offset)
            cols["feature"].append(nodes["feature_idx"].astype(np.int64))
            cols["threshold"].append(nodes["num_threshold"].astype(np.float64))
            cols["left"].append(nodes["left"].astype(np.int64) + offset)
            cols["right"].append(nodes["right"].astype(np.int64) + offset)
            cols["leaf"].append(nodes["is_leaf"].astype(np.bool_))
            cols["value"].append(nodes["value"].astype(np.float64))
            cols["missing_left"].append(nodes["missing_go_to_left"].astype(np.bool_))
            offset += len(nodes)
        self.arrays_ = {k: np.concatenate(v) for k, v in cols.items()}
        self.arrays_["roots"] = np.asarray(roots, np.int64)
        self.arrays_["baseline"] = np.asarray([float(np.ravel(clf._baseline_prediction)[0])])
        self.n_features_ = int(np.asarray(X).shape[1])
        return self

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """(n,) raw score (log-odds)."""
        X = np.ascontiguousarray(X, np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features_:
            raise ParameterError(f"verifier features: expected (n, {self.n_features_}), got {X.shape}")
        a = self.arrays_
        return _raw(X, a["feature"], a["threshold"], a["left"], a["right"], a["leaf"], a["value"],
                    a["missing_left"], a["roots"], float(a["baseline"][0]))

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """(n,) P(ingredient)."""
        return 1.0 / (1.0 + np.exp(-np.clip(self.decision_function(X), -50, 50)))

    # ------------------------------------------------------------------ persistence (no pickle)
    def get_params(self) -> dict:
        return {"max_iter": self.max_iter, "max_leaf_nodes": self.max_leaf_nodes,
                "learning_rate": self.learning_rate, "random_state": self.random_state,
                "n_features": self.n_features_}

    def get_arrays(self) -> dict[str, np.ndarray]:
        return dict(self.arrays_)

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict[str, np.ndarray]) -> "BoostedTrees":
        p = dict(params)
        n_features = int(p.pop("n_features"))
        m = cls(**p)
        need = ("feature", "threshold", "left", "right", "leaf", "value", "missing_left", "roots", "baseline")
        missing = [k for k in need if k not in arrays]
        if missing:
            raise ParameterError(f"verifier arrays missing: {missing}")
        m.arrays_ = {k: np.asarray(arrays[k]) for k in need}
        n = len(m.arrays_["feature"])
        a = m.arrays_

        def out_of(x: np.ndarray, limit: int) -> bool:
            return bool(len(x)) and (x.min() < 0 or x.max() >= limit)

        if any(len(a[k]) != n for k in need[:7]):
            raise ParameterError("verifier arrays are inconsistent")
        leaf = a["leaf"].astype(np.bool_)
        if out_of(a["left"], n) or out_of(a["right"], n) or out_of(a["roots"], n) \
                or out_of(a["feature"][~leaf], n_features):
            raise ParameterError("verifier arrays are inconsistent")
        m.arrays_["leaf"] = leaf
        m.arrays_["missing_left"] = a["missing_left"].astype(np.bool_)
        m.n_features_ = n_features
        return m
