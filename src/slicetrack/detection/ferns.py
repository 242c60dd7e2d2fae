"""The ensemble classifier of the cascade (paper 5.2.2, eq. 3; TLD's random ferns).

Every window is resampled to a small patch (15 x 15, area-averaged straight from an integral image,
so thousands of windows cost a few gathers each: :meth:`~slicetrack.detection.tiles.TileFeatures.patches`). Each of ``E`` base classifiers
makes ``Q`` pixel comparisons on the patch (pairs in one row or one column, as TLD draws them); the
``Q`` bits index a table of posteriors ``N_P / (N_P + N_N)`` counted on the training patches, and
the score of a window is the mean posterior over the base classifiers.
"""

from __future__ import annotations

import numpy as np

from slicetrack.errors import ParameterError

__all__ = ["FernEnsemble"]


class FernEnsemble:
    """Random ferns over normalised patches (scikit-learn style).

    Parameters
    ----------
    n_ferns : int
        Base classifiers E (TLD: 10).
    n_comparisons : int
        Pixel comparisons Q per base classifier (TLD: 13).
    patch_size : int
        Side of the normalised patch (TLD: 15).
    random_state : int
        Seed of the comparisons.

    Attributes
    ----------
    comparisons_ : (E, Q, 4) int
        ``y1, x1, y2, x2`` of each comparison.
    positives_, negatives_ : (E, 2**Q) float64
        Training patches counted per code.
    """

    def __init__(self, *, n_ferns: int = 10, n_comparisons: int = 13, patch_size: int = 15,
                 random_state: int = 0) -> None:
        self.n_ferns = n_ferns
        self.n_comparisons = n_comparisons
        self.patch_size = patch_size
        self.random_state = random_state

    # ------------------------------------------------------------------ training
    def _draw(self) -> np.ndarray:
        if not 1 <= self.n_comparisons <= 20 or self.n_ferns < 1:
            raise ParameterError("ferns need 1 <= comparisons <= 20 and at least one fern")
        rng = np.random.default_rng(self.random_state)
        s = self.patch_size
        comps = np.empty((self.n_ferns, self.n_comparisons, 4), dtype=np.int64)
        for e in range(self.n_ferns):
            for q in range(self.n_comparisons):
                a, b = rng.choice(s, 2, replace=False)
                c = rng.integers(s)
                comps[e, q] = (c, a, c, b) if rng.random() < 0.5 else (a, c, b, c)   # same row or column
        return comps

    def codes(self, patches: np.ndarray) -> np.ndarray:
        """(n, E) int64 binary codes of patches (n, s, s)."""
        p = np.asarray(patches, dtype=np.float32)
        c = self.comparisons_
        bits = p[:, c[..., 0], c[..., 1]] > p[:, c[..., 2], c[..., 3]]           # (n, E, Q)
        weights = (1 << np.arange(self.n_comparisons, dtype=np.int64))
        return bits.astype(np.int64) @ weights

    def fit(self, patches: np.ndarray, labels: np.ndarray) -> "FernEnsemble":
        """Count codes of positive (label 1) and negative (0) patches.

        Parameters
        ----------
        patches : (n, s, s)
        labels : (n,) {0, 1}
        """
        self.comparisons_ = self._draw()
        size = 1 << self.n_comparisons
        self.positives_ = np.zeros((self.n_ferns, size))
        self.negatives_ = np.zeros((self.n_ferns, size))
        return self.partial_fit(patches, labels)

    def partial_fit(self, patches: np.ndarray, labels: np.ndarray) -> "FernEnsemble":
        """Add patches to the counts (bootstrapping with hard negatives)."""
        labels = np.asarray(labels).astype(bool)
        codes = self.codes(patches)
        for e in range(self.n_ferns):
            np.add.at(self.positives_[e], codes[labels, e], 1.0)
            np.add.at(self.negatives_[e], codes[~labels, e], 1.0)
        return self

    # ------------------------------------------------------------------ scoring
    def posteriors(self, patches: np.ndarray) -> np.ndarray:
        """(n, E) posterior ``N_P / (N_P + N_N)`` of each base classifier (0 for unseen codes)."""
        codes = self.codes(patches)
        e = np.arange(self.n_ferns)[None, :]
        npos, nneg = self.positives_[e, codes], self.negatives_[e, codes]
        total = npos + nneg
        return np.where(total > 0, npos / np.maximum(total, 1), 0.0)

    def predict_proba(self, patches: np.ndarray) -> np.ndarray:
        """(n,) mean posterior over the base classifiers (eq. 3)."""
        return self.posteriors(patches).mean(axis=1)

    # ------------------------------------------------------------------ persistence (no pickle)
    def get_arrays(self) -> dict[str, np.ndarray]:
        return {"comparisons": self.comparisons_, "positives": self.positives_, "negatives": self.negatives_}

    def get_params(self) -> dict:
        return {"n_ferns": self.n_ferns, "n_comparisons": self.n_comparisons, "patch_size": self.patch_size,
                "random_state": self.random_state}

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict[str, np.ndarray]) -> "FernEnsemble":
        f = cls(**params)
        f.comparisons_ = np.asarray(arrays["comparisons"], dtype=np.int64)
        f.positives_ = np.asarray(arrays["positives"], dtype=np.float64)
        f.negatives_ = np.asarray(arrays["negatives"], dtype=np.float64)
        if f.comparisons_.shape != (f.n_ferns, f.n_comparisons, 4) or \
                f.positives_.shape != (f.n_ferns, 1 << f.n_comparisons):
            raise ParameterError("fern arrays do not match their parameters")
        return f
