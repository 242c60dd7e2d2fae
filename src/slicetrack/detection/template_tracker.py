"""Template tracking of one ingredient from slice to slice (paper 5.3.1; MDP_Tracking's LK tracker).

A grid of points (10 x 10) inside the box is followed by pyramidal Lucas-Kanade optical flow
(``cv2.calcOpticalFlowPyrLK``) forward to the next slice and back again; points whose
forward-backward error and patch similarity (normalised cross-correlation) are worse than the
median are dropped, and the box moves by the median displacement of the rest and scales by the
median change of their pairwise distances (median flow, as TLD and MDP do). The track is lost when
the median forward-backward error exceeds ``fb_max`` pixels, too few points survive, the box
leaves the image, or the box lands on empty slice (the cylinder has ended).

Slices are sparse (thin rings and strips on black), so both images are blurred before the flow
is computed: LK needs gradients, and a ring of one-pixel points has none between its points.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["LKParams", "TrackStep", "GridFlow", "TemplateTracker", "prepare"]


@dataclass(frozen=True)
class LKParams:
    """Parameters of the template tracker (MDP_Tracking's defaults where they apply).

    Parameters
    ----------
    grid : int
        Points per side of the grid in the box (10: 100 points).
    fb_max : float
        Lost when the median forward-backward error exceeds this, pixels (10).
    window : int
        LK window side, pixels.
    levels : int
        Pyramid levels.
    blur : float
        Gaussian sigma applied to both slices before the flow, pixels.
    min_points : int
        Lost with fewer reliable points than this.
    min_occupied : int
        Lost when the new box covers fewer occupied slice pixels than this.
    """

    grid: int = 10
    fb_max: float = 10.0
    window: int = 15
    levels: int = 3
    blur: float = 1.5
    min_points: int = 5
    min_occupied: int = 3


@dataclass(frozen=True)
class TrackStep:
    """The outcome of one step.

    Attributes
    ----------
    box : (4,) float or None
        ``left, top, width, height`` (MOT convention) in the new slice; None when lost.
    fb_error : float
        Median forward-backward error of the grid, pixels.
    ncc : float
        Median normalised cross-correlation of the points' patches.
    reason : str
        Empty when tracked, else why the template was lost.
    """

    box: tuple[float, float, float, float] | None
    fb_error: float
    ncc: float
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.box is not None


def prepare(img: np.ndarray, *, blur: float = LKParams.blur) -> np.ndarray:
    """A slice made ready for the flow: grey, blurred and stretched to the full 8-bit range.

    Parameters
    ----------
    img : (H, W) or (H, W, 3) uint8

    Returns
    -------
    (H, W) uint8
    """
    img = np.asarray(img)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    img = img.astype(np.uint8, copy=False)
    if blur > 0:
        k = int(2 * round(3 * blur) + 1)
        img = cv2.GaussianBlur(img, (k, k), blur)
        # stretch so the blurred ring keeps a usable contrast
        m = int(img.max())
        if 0 < m < 255:
            img = cv2.convertScaleAbs(img, alpha=255.0 / m)
    return img


def _ncc(a: np.ndarray, b: np.ndarray, pa: np.ndarray, pb: np.ndarray, half: int = 4) -> np.ndarray:
    """NCC of the (2 half + 1)^2 patches around matched points ``pa`` in ``a`` and ``pb`` in ``b``.

    Parameters
    ----------
    a, b : (H, W) uint8
    pa, pb : (n, 2) float
        ``x, y`` sub-pixel positions.

    Returns
    -------
    (n,) float64 in [-1, 1]; 0 where a patch is flat.
    """
    n = len(pa)
    if n == 0:
        return np.zeros(0)
    off = np.arange(-half, half + 1, dtype=np.float32)
    side = len(off)

    def patches(img, p):
        mx = (np.asarray(p[:, 0], np.float32)[:, None, None] + off[None, None, :]).repeat(side, 1)
        my = (np.asarray(p[:, 1], np.float32)[:, None, None] + off[None, :, None]).repeat(side, 2)
        out = cv2.remap(img, mx.reshape(n * side, side), my.reshape(n * side, side), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(n, side * side).astype(np.float64)

    x, y = patches(a, pa), patches(b, pb)
    x -= x.mean(axis=1, keepdims=True)
    y -= y.mean(axis=1, keepdims=True)
    den = np.sqrt((x * x).sum(1) * (y * y).sum(1))
    num = (x * y).sum(1)
    return np.where(den > 1e-9, num / np.maximum(den, 1e-12), 0.0)


@dataclass(frozen=True)
class GridFlow:
    """Pyramidal LK of a grid of box points from one slice to another, forward and back.

    Attributes
    ----------
    src : (n, 2) float32
        The grid points (``x, y``, 0-based pixels) of the template box, row by row.
    dst : (n, 2) float32
        Where the flow put them in the other slice.
    fb : (n,) float64
        Forward-backward error per point, pixels (inf where LK failed).
    ncc : (n,) float64
        NCC of the patches around each point and its match (0 where LK failed).
    grid : int
        Points per side (``n = grid ** 2``).
    """

    src: np.ndarray
    dst: np.ndarray
    fb: np.ndarray
    ncc: np.ndarray
    grid: int

    @property
    def ok(self) -> np.ndarray:
        """(n,) bool: points LK followed both ways."""
        return np.isfinite(self.fb)

    def median_fb(self, part: str = "all") -> float:
        """Median FB error over the whole grid or one half of it (``left, right, upper, lower``);
        inf when no point of that part was followed (the 5 values of the association feature)."""
        g = self.grid
        r, c = np.divmod(np.arange(g * g), g)
        sel = {"all": np.ones(g * g, bool), "left": c < g / 2, "right": c >= g / 2,
               "upper": r < g / 2, "lower": r >= g / 2}[part]
        v = self.fb[sel & self.ok]
        return float(np.median(v)) if len(v) else float("inf")


class TemplateTracker:
    """Follows a box from one slice to the next by median flow.

    Parameters
    ----------
    params : LKParams, optional
    """

    def __init__(self, *, params: LKParams | None = None) -> None:
        self.params = params or LKParams()

    def prepare(self, img: np.ndarray) -> np.ndarray:
        """:func:`prepare` with this tracker's blur: do it once per slice and use the ``*_prepared``
        methods when one slice serves many boxes."""
        return prepare(img, blur=self.params.blur)

    def flow(self, a: np.ndarray, b: np.ndarray, box: tuple[float, float, float, float], *,
             init: tuple[float, float, float, float] | None = None) -> GridFlow:
        """LK of the box's grid from prepared slice ``a`` to prepared slice ``b``.

        Parameters
        ----------
        a, b : (H, W) uint8
            Slices made by :meth:`prepare`.
        box : (4,)
            ``left, top, width, height`` (MOT convention) in ``a``.
        init : (4,), optional
            Where to start the points in ``b`` (a proposal's box, as MDP_Tracking associates); the
            same grid placed on that box. Default: the grid of ``box`` itself.
        """
        p = self.params
        pts = self._grid(box)
        start = pts if init is None else self._grid(init)
        h_img, w_img = a.shape[:2]
        # LK on a crop around both grids: pyramids of a whole slice would dominate the cost
        reach = p.window * (2 ** p.levels) + 2
        both = np.concatenate([pts, start])
        c0 = max(0, int(np.floor(both[:, 0].min())) - reach)
        r0 = max(0, int(np.floor(both[:, 1].min())) - reach)
        c1 = min(w_img, int(np.ceil(both[:, 0].max())) + reach + 1)
        r1 = min(h_img, int(np.ceil(both[:, 1].max())) + reach + 1)
        n = len(pts)
        if c1 - c0 < 2 or r1 - r0 < 2:
            return GridFlow(pts, pts.copy(), np.full(n, np.inf), np.zeros(n), p.grid)
        ca, cb = np.ascontiguousarray(a[r0:r1, c0:c1]), np.ascontiguousarray(b[r0:r1, c0:c1])
        shift = np.array([c0, r0], np.float32)
        src = (pts - shift).reshape(-1, 1, 2)
        guess = (start - shift).reshape(-1, 1, 2).copy()
        win = (p.window, p.window)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
        fwd, st1, _ = cv2.calcOpticalFlowPyrLK(ca, cb, src, guess, winSize=win, maxLevel=p.levels, criteria=crit,
                                               flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(cb, ca, fwd, src.copy(), winSize=win, maxLevel=p.levels,
                                                criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        good = (st1.ravel() == 1) & (st2.ravel() == 1)
        fb = np.where(good, np.linalg.norm(src[:, 0] - back[:, 0], axis=1), np.inf)
        ncc = np.zeros(n)
        if good.any():
            ncc[good] = _ncc(ca, cb, src[good, 0], fwd[good, 0])
        return GridFlow(pts, fwd[:, 0] + shift, fb, ncc, p.grid)

    def _grid(self, box) -> np.ndarray:
        left, top, w, h = (float(x) for x in box)
        x0, y0 = left - 1.0, top - 1.0            # 0-based continuous corner
        g = self.params.grid
        xs = np.linspace(x0, x0 + w - 1, g) if w > 1 else np.full(g, x0)
        ys = np.linspace(y0, y0 + h - 1, g) if h > 1 else np.full(g, y0)
        return np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2).astype(np.float32)

    def box_from_flow(self, flow: GridFlow, box: tuple[float, float, float, float],
                      image_shape: tuple[int, int]) -> TrackStep:
        """Median flow: the box the reliable points of ``flow`` carry ``box`` to (or why not)."""
        p = self.params
        left, top, w, h = (float(x) for x in box)
        x0, y0 = left - 1.0, top - 1.0
        h_img, w_img = image_shape[:2]
        good = flow.ok
        if good.sum() < p.min_points:
            return TrackStep(None, float("inf"), 0.0, "lost: too few points followed")
        pa, pb = flow.src[good], flow.dst[good]
        fb, ncc = flow.fb[good], flow.ncc[good]
        fb_med, ncc_med = float(np.median(fb)), float(np.median(ncc))
        if fb_med > p.fb_max:
            return TrackStep(None, fb_med, ncc_med, "lost: forward-backward error")
        keep = (fb <= fb_med) & (ncc >= ncc_med)
        if keep.sum() < p.min_points:
            keep = fb <= fb_med
        if keep.sum() < p.min_points:
            return TrackStep(None, fb_med, ncc_med, "lost: too few reliable points")
        pa, pb = pa[keep], pb[keep]
        d = np.median(pb - pa, axis=0)
        scale = 1.0
        if len(pa) >= 2:
            i, j = np.triu_indices(len(pa), 1)
            da = np.linalg.norm(pa[i] - pa[j], axis=1)
            db = np.linalg.norm(pb[i] - pb[j], axis=1)
            ok = da > 1e-6
            if ok.any():
                scale = float(np.clip(np.median(db[ok] / da[ok]), 0.5, 2.0))
        cx, cy = x0 + (w - 1) / 2 + d[0], y0 + (h - 1) / 2 + d[1]
        nw, nh = max(1.0, w * scale), max(1.0, h * scale)
        nx0, ny0 = cx - (nw - 1) / 2, cy - (nh - 1) / 2
        if nx0 + nw < 0 or ny0 + nh < 0 or nx0 >= w_img or ny0 >= h_img:
            return TrackStep(None, fb_med, ncc_med, "lost: left the image")
        return TrackStep((nx0 + 1.0, ny0 + 1.0, nw, nh), fb_med, ncc_med)

    def step(self, prev_img: np.ndarray, next_img: np.ndarray,
             box: tuple[float, float, float, float]) -> TrackStep:
        """Track ``box`` (MOT convention) from ``prev_img`` to ``next_img`` (raw slices)."""
        nxt = np.asarray(next_img)
        if self._empty_near(nxt, box):   # before the blur: the common case at a cylinder's end
            return TrackStep(None, float("nan"), float("nan"), "lost: empty slice under the box")
        return self.step_prepared(self.prepare(prev_img), self.prepare(nxt), nxt, box)

    def step_prepared(self, a: np.ndarray, b: np.ndarray, next_raw: np.ndarray,
                      box: tuple[float, float, float, float]) -> TrackStep:
        """:meth:`step` on slices made by :meth:`prepare`; ``next_raw`` is the raw next slice (its
        occupied pixels decide whether the cylinder has ended)."""
        if self._empty_near(next_raw, box):
            return TrackStep(None, float("nan"), float("nan"), "lost: empty slice under the box")
        step = self.box_from_flow(self.flow(a, b, box), box, next_raw.shape)
        if not step.ok:
            return step
        nx0, ny0, nw, nh = step.box
        h_img, w_img = next_raw.shape[:2]
        c0, r0 = max(0, int(np.floor(nx0 - 1))), max(0, int(np.floor(ny0 - 1)))
        c1, r1 = min(w_img, int(np.ceil(nx0 - 1 + nw))), min(h_img, int(np.ceil(ny0 - 1 + nh)))
        if int(np.count_nonzero(next_raw[r0:r1, c0:c1])) < self.params.min_occupied:
            return TrackStep(None, step.fb_error, step.ncc, "lost: empty slice under the box")
        return step

    def _empty_near(self, nxt: np.ndarray, box) -> bool:
        """Nothing at all near the box in the next slice: the cylinder has ended (no flow to compute)."""
        left, top, w, h = (float(x) for x in box)
        x0, y0 = left - 1.0, top - 1.0
        h_img, w_img = nxt.shape[:2]
        r0, r1 = max(0, int(y0 - h / 2)), min(h_img, int(np.ceil(y0 + 1.5 * h)))
        c0, c1 = max(0, int(x0 - w / 2)), min(w_img, int(np.ceil(x0 + 1.5 * w)))
        return np.count_nonzero(nxt[r0:r1, c0:c1]) < self.params.min_occupied

    def propagate(self, image_at: Callable[[int], np.ndarray], box: tuple[float, float, float, float], start: int,
                  *, direction: int = 1, last: int, max_frames: int | None = None,
                  should_stop: Callable[[], bool] | None = None) -> tuple[list[tuple[int, tuple]], str]:
        """Follow a box from frame ``start`` frame by frame until it is lost.

        Parameters
        ----------
        image_at : callable
            ``image_at(frame)`` gives a slice image.
        box : (4,)
            The box at ``start``.
        start : int
        direction : {1, -1}
            Forward or backward through the sequence.
        last : int
            The last frame to reach in that direction (1 or the sequence length).
        max_frames : int, optional
        should_stop : callable, optional
            Polled each frame (a cancel button).

        Returns
        -------
        boxes : list of (frame, box)
            The proposals, not including ``start``.
        reason : str
            Why it stopped.
        """
        if direction not in (1, -1):
            raise ValueError("direction must be 1 or -1")
        out: list[tuple[int, tuple]] = []
        frame, prev = start, self.prepare(image_at(start))
        limit = max_frames if max_frames is not None else abs(last - start)
        while len(out) < limit and (frame + direction - last) * direction <= 0:
            if should_stop is not None and should_stop():
                return out, "cancelled"
            raw = np.asarray(image_at(frame + direction))
            if self._empty_near(raw, box):
                return out, "lost: empty slice under the box"
            nxt = self.prepare(raw)
            step = self.step_prepared(prev, nxt, raw, box)
            if not step.ok:
                return out, step.reason
            frame += direction
            box = step.box
            out.append((frame, box))
            prev = nxt
        return out, "reached the end"
