"""The part-based stage of the cascade (paper 5.2.2, eq. 1-2, after Felzenszwalb's DPM).

A window is described by a root grid of HOG-like cells and by a grid at twice that resolution on
which ``n`` part filters sit at anchors and may move by up to ``max_shift`` cells, paying the
quadratic deformation cost ``d_m . (dx, dy, dx^2, dy^2)``. The score of a window is

    s_d = F_r . phi_root + sum_m max_(dx, dy) [F_m . phi_m(anchor_m + (dx, dy)) - d_m . v_d(dx, dy)] + b

Training is the latent SVM of DPM: a root filter first, parts initialised from the root filter
interpolated to the finer grid, then rounds in which every positive takes its best part placement,
every negative its highest-scoring one (the hard placements), and one linear SVM learns root,
parts and deformation weights together. It is an estimator on precomputed feature arrays
(:func:`~slicetrack.detection.tiles.window_descriptors`), so it never sees images.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from slicetrack.detection.hog import CHANNELS
from slicetrack.errors import ParameterError

__all__ = ["PartLayout", "PartModel"]


@dataclass(frozen=True)
class PartLayout:
    """Where the filters sit.

    Parameters
    ----------
    root : (int, int)
        Root grid (rows, cols).
    parts : tuple of (int, int)
        Top-left cell of each part on the finer grid (twice the root's resolution).
    part_size : int
        A part covers part_size x part_size cells of the finer grid.
    max_shift : int
        Displacement range of a part, finer-grid cells each way.
    """

    root: tuple[int, int] = (6, 6)
    parts: tuple[tuple[int, int], ...] = ((1, 1), (1, 7), (7, 1), (7, 7), (4, 4))
    part_size: int = 4
    max_shift: int = 2

    def __post_init__(self) -> None:
        if len(self.parts) < 4:
            raise ParameterError("the part-based stage needs at least four part filters")
        fr, fc = self.fine
        for r, c in self.parts:
            if not (0 <= r <= fr - self.part_size and 0 <= c <= fc - self.part_size):
                raise ParameterError(f"part at {(r, c)} leaves the {fr} x {fc} grid")

    @property
    def fine(self) -> tuple[int, int]:
        return (2 * self.root[0], 2 * self.root[1])

    @property
    def shifts(self) -> np.ndarray:
        """(D, 2) displacements (dy, dx), row-major."""
        r = np.arange(-self.max_shift, self.max_shift + 1)
        dy, dx = np.meshgrid(r, r, indexing="ij")
        return np.stack([dy.ravel(), dx.ravel()], axis=1)


def _part_blocks(fine: np.ndarray, layout: PartLayout, m: int) -> np.ndarray:
    """(n, D, ps, ps, ch): the blocks part m covers at every displacement."""
    r0, c0 = layout.parts[m]
    s, ps = layout.max_shift, layout.part_size
    # with the grid padded by s, displacement (dy, dx) puts the part at (r0 + s + dy, c0 + s + dx)
    sub = fine[:, r0:r0 + ps + 2 * s, c0:c0 + ps + 2 * s]
    view = np.lib.stride_tricks.sliding_window_view(sub, (ps, ps), axis=(1, 2))   # (n, 2s+1, 2s+1, ch, ps, ps)
    view = np.moveaxis(view, 3, -1)                                                  # (n, 2s+1, 2s+1, ps, ps, ch)
    n = fine.shape[0]
    return view.reshape(n, (2 * s + 1) ** 2, ps, ps, fine.shape[-1])


#: windows whose part responses are computed side by side
_LANES = 32


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _responses(fine: np.ndarray, filters: np.ndarray, anchors: np.ndarray, s: int, cost: np.ndarray,
               ln: int) -> np.ndarray:
    """(n, n_parts, D) filter response of every part at every displacement minus its cost; the
    displacements in :attr:`PartLayout.shifts` order (dy major).

    Each response is a float64 sum of float32 products in (row, column, channel) order, bit for bit
    that of one window at a time. ``ln`` windows (:data:`_LANES`; an argument, not a constant, so
    that the compiler vectorises the runs rather than unrolling them) are laid side by side, window last, in rows of
    (grid row, channel, grid column), so that for one filter value the products of all windows at
    all ``2 s + 1`` column shifts are one contiguous run the compiler turns into vector
    instructions; each response still adds its products in its own order, so nothing is
    reassociated (the indices are unsigned: a signed one's wrap-around test kept the loop scalar).
    1.6-2x faster than eight windows in scalar registers."""
    n, R, C, ch = fine.shape
    P, ps = filters.shape[0], filters.shape[1]
    side = 2 * s + 1
    span = side * ln                                    # one row of products: every dx, every window
    out = np.empty((n, P, side * side))
    lanes = np.zeros(R * ch * C * ln, np.float32)      # (R, ch, C, ln)
    acc = np.empty(side * span)                         # (dy, dx, window)
    for i0 in range(0, n, ln):
        nb = min(ln, n - i0)
        for j in range(nb):
            for r in range(R):
                for c in range(C):
                    for k in range(ch):
                        lanes[np.uintp(((r * ch + k) * C + c) * ln + j)] = fine[i0 + j, r, c, k]
        for m in range(P):
            r0, c0 = anchors[m, 0], anchors[m, 1]
            acc[:] = 0.0
            for a in range(ps):
                for b in range(ps):
                    for k in range(ch):
                        f = filters[m, a, b, k]
                        for dy in range(side):
                            src = ((r0 + dy + a) * ch + k) * C * ln + (c0 + b) * ln
                            dst = dy * span
                            for t in range(span):
                                acc[np.uintp(dst + t)] += lanes[np.uintp(src + t)] * f
            for d in range(side * side):
                for j in range(nb):
                    out[i0 + j, m, d] = acc[np.uintp(d * ln + j)] - cost[m, d]
    return out


class PartModel:
    """Root filter, part filters and deformation costs (scikit-learn style).

    Parameters
    ----------
    layout : PartLayout
    C : float
        Inverse regularisation of the linear SVM.
    latent_iterations : int
        Rounds of re-placing the parts and retraining.
    random_state : int

    Attributes
    ----------
    root_ : (R, C, ch) float64
    parts_ : (n_parts, ps, ps, ch) float64
    deformation_ : (n_parts, 4) float64
        Costs of (dx, dy, dx^2, dy^2); the quadratic ones are kept positive.
    bias_ : float
    """

    def __init__(self, *, layout: PartLayout | None = None, C: float = 0.05, latent_iterations: int = 2,
                 random_state: int = 0) -> None:
        self.layout = layout or PartLayout()
        self.C = C
        self.latent_iterations = latent_iterations
        self.random_state = random_state

    # ------------------------------------------------------------------ scoring
    def _deform(self) -> np.ndarray:
        """(n_parts, D) deformation cost of every displacement."""
        d = self.layout.shifts.astype(np.float64)
        v = np.stack([d[:, 1], d[:, 0], d[:, 1] ** 2, d[:, 0] ** 2], axis=1)   # (dx, dy, dx^2, dy^2)
        return self.deformation_ @ v.T

    def part_responses(self, fine: np.ndarray) -> np.ndarray:
        """(n, n_parts, D) part filter responses minus deformation costs."""
        L = self.layout
        anchors = np.asarray(L.parts, np.int64)
        return _responses(np.ascontiguousarray(fine, np.float32), np.ascontiguousarray(self.parts_, np.float32),
                          anchors, L.max_shift, self._deform(), _LANES)

    def root_scores(self, root: np.ndarray) -> np.ndarray:
        """(n,) root filter response plus bias (the cheap first test of the cascade)."""
        root = np.asarray(root)
        return root.reshape(len(root), -1) @ self.root_.reshape(-1) + self.bias_     # one BLAS product

    def decision_function(self, root: np.ndarray, fine: np.ndarray) -> np.ndarray:
        """(n,) the location score s_d of eq. 1."""
        return self.root_scores(root) + self.part_responses(fine).max(axis=2).sum(axis=1)

    def best_shifts(self, fine: np.ndarray) -> np.ndarray:
        """(n, n_parts) index of each part's best displacement."""
        return self.part_responses(fine).argmax(axis=2)

    # ------------------------------------------------------------------ training
    def _joint(self, root: np.ndarray, fine: np.ndarray, shifts: np.ndarray) -> np.ndarray:
        """Feature vectors [root, part blocks at their shifts, -v_d] for the linear SVM."""
        n = root.shape[0]
        cols = [root.reshape(n, -1)]
        d = self.layout.shifts
        for m in range(len(self.layout.parts)):
            blocks = _part_blocks(fine, self.layout, m)
            cols.append(blocks[np.arange(n), shifts[:, m]].reshape(n, -1))
            dy, dx = d[shifts[:, m], 0].astype(np.float64), d[shifts[:, m], 1].astype(np.float64)
            cols.append(-np.stack([dx, dy, dx * dx, dy * dy], axis=1))
        return np.concatenate(cols, axis=1)

    def _split(self, w: np.ndarray, b: float) -> None:
        L = self.layout
        ch = CHANNELS
        k = L.root[0] * L.root[1] * ch
        self.root_ = w[:k].reshape(L.root[0], L.root[1], ch)
        parts, deform = [], []
        size = L.part_size * L.part_size * ch
        for m in range(len(L.parts)):
            parts.append(w[k:k + size].reshape(L.part_size, L.part_size, ch))
            k += size
            deform.append(w[k:k + 4])
            k += 4
        self.parts_ = np.stack(parts)
        dm = np.stack(deform)
        dm[:, 2:] = np.maximum(dm[:, 2:], 1e-3)       # a part must pay to move
        self.deformation_ = dm
        self.bias_ = float(b)

    def fit(self, root: np.ndarray, fine: np.ndarray, labels: np.ndarray) -> "PartModel":
        """Train on features of positive (1) and negative (0) windows.

        Parameters
        ----------
        root : (n, R, C, ch)
        fine : (n, 2R + 2s, 2C + 2s, ch)
        labels : (n,)
        """
        from sklearn.svm import LinearSVC

        y = np.asarray(labels).astype(int)
        if len(set(y.tolist())) != 2:
            raise ParameterError("the part-based stage needs positive and negative windows")
        L = self.layout
        svm = LinearSVC(C=self.C, class_weight="balanced", max_iter=5000, random_state=self.random_state)
        svm.fit(root.reshape(len(y), -1), y)
        self.root_ = svm.coef_[0].reshape(L.root[0], L.root[1], CHANNELS)
        self.bias_ = float(svm.intercept_[0])
        # parts start as the root filter interpolated to the finer grid, cut at each anchor
        up = np.repeat(np.repeat(self.root_, 2, axis=0), 2, axis=1)
        self.parts_ = np.stack([up[r:r + L.part_size, c:c + L.part_size] for r, c in L.parts]) * 0.5
        self.deformation_ = np.tile([0.0, 0.0, 0.1, 0.1], (len(L.parts), 1))
        centre = int(np.flatnonzero((L.shifts == 0).all(axis=1))[0])
        shifts = np.full((len(y), len(L.parts)), centre)
        for _ in range(max(1, self.latent_iterations)):
            X = self._joint(root, fine, shifts)
            svm = LinearSVC(C=self.C, class_weight="balanced", max_iter=5000, random_state=self.random_state)
            svm.fit(X, y)
            self._split(svm.coef_[0], svm.intercept_[0])
            shifts = self.best_shifts(fine)      # latent placement: positives and (hard) negatives alike
        return self

    # ------------------------------------------------------------------ persistence (no pickle)
    def get_params(self) -> dict:
        L = self.layout
        return {"root": list(L.root), "parts": [list(p) for p in L.parts], "part_size": L.part_size,
                "max_shift": L.max_shift, "C": self.C, "latent_iterations": self.latent_iterations,
                "random_state": self.random_state}

    def get_arrays(self) -> dict[str, np.ndarray]:
        return {"root": self.root_, "parts": self.parts_, "deformation": self.deformation_,
                "bias": np.array([self.bias_])}

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict[str, np.ndarray]) -> "PartModel":
        layout = PartLayout(root=tuple(params["root"]), parts=tuple(tuple(p) for p in params["parts"]),
                            part_size=params["part_size"], max_shift=params["max_shift"])
        m = cls(layout=layout, C=params["C"], latent_iterations=params["latent_iterations"],
                random_state=params["random_state"])
        m.root_ = np.asarray(arrays["root"], np.float64)
        m.parts_ = np.asarray(arrays["parts"], np.float64)
        m.deformation_ = np.asarray(arrays["deformation"], np.float64)
        m.bias_ = float(np.asarray(arrays["bias"]).ravel()[0])
        if m.root_.shape != (*layout.root, CHANNELS) or m.parts_.shape[0] != len(layout.parts):
            raise ParameterError("part-model arrays do not match their layout")
        return m
