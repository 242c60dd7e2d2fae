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

__all__ = ["LKParams", "TrackStep", "TemplateTracker"]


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


def _prepare(img: np.ndarray, blur: float) -> np.ndarray:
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
    """NCC of the (2 half + 1)^2 patches around matched points ``pa`` in ``a`` and ``pb`` in ``b``."""
    size = (2 * half + 1, 2 * half + 1)
    out = np.empty(len(pa))
    for k, (p, q) in enumerate(zip(pa, pb)):
        x = cv2.getRectSubPix(a, size, (float(p[0]), float(p[1]))).astype(np.float32).ravel()
        y = cv2.getRectSubPix(b, size, (float(q[0]), float(q[1]))).astype(np.float32).ravel()
        x -= x.mean()
        y -= y.mean()
        den = float(np.sqrt((x @ x) * (y @ y)))
        out[k] = float(x @ y) / den if den > 1e-9 else 0.0
    return out


class TemplateTracker:
    """Follows a box from one slice to the next by median flow.

    Parameters
    ----------
    params : LKParams, optional
    """

    def __init__(self, *, params: LKParams | None = None) -> None:
        self.params = params or LKParams()

    def step(self, prev_img: np.ndarray, next_img: np.ndarray,
             box: tuple[float, float, float, float]) -> TrackStep:
        """Track ``box`` (MOT convention) from ``prev_img`` to ``next_img``."""
        p = self.params
        left, top, w, h = (float(x) for x in box)
        x0, y0 = left - 1.0, top - 1.0            # 0-based continuous corner
        nxt = np.asarray(next_img)
        h_img, w_img = nxt.shape[:2]
        # nothing at all near the box in the next slice: the cylinder has ended (no flow to compute)
        r0, r1 = max(0, int(y0 - h / 2)), min(h_img, int(np.ceil(y0 + 1.5 * h)))
        c0, c1 = max(0, int(x0 - w / 2)), min(w_img, int(np.ceil(x0 + 1.5 * w)))
        if np.count_nonzero(nxt[r0:r1, c0:c1]) < p.min_occupied:
            return TrackStep(None, float("nan"), float("nan"), "lost: empty slice under the box")
        a, b = _prepare(prev_img, p.blur), _prepare(next_img, p.blur)
        xs = np.linspace(x0, x0 + w - 1, p.grid) if w > 1 else np.full(p.grid, x0)
        ys = np.linspace(y0, y0 + h - 1, p.grid) if h > 1 else np.full(p.grid, y0)
        pts = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 1, 2).astype(np.float32)
        win = (p.window, p.window)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
        fwd, st1, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=win, maxLevel=p.levels, criteria=crit)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, fwd, None, winSize=win, maxLevel=p.levels, criteria=crit)
        good = (st1.ravel() == 1) & (st2.ravel() == 1)
        if good.sum() < p.min_points:
            return TrackStep(None, float("inf"), 0.0, "lost: too few points followed")
        pa, pb = pts[good, 0], fwd[good, 0]
        fb = np.linalg.norm(pa - back[good, 0], axis=1)
        ncc = _ncc(a, b, pa, pb)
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
        c0, r0 = max(0, int(np.floor(nx0))), max(0, int(np.floor(ny0)))
        c1, r1 = min(w_img, int(np.ceil(nx0 + nw))), min(h_img, int(np.ceil(ny0 + nh)))
        occupied = int(np.count_nonzero(np.asarray(next_img)[r0:r1, c0:c1]))
        if occupied < p.min_occupied:
            return TrackStep(None, fb_med, ncc_med, "lost: empty slice under the box")
        return TrackStep((nx0 + 1.0, ny0 + 1.0, nw, nh), fb_med, ncc_med)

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
        frame, prev = start, image_at(start)
        limit = max_frames if max_frames is not None else abs(last - start)
        while len(out) < limit and (frame + direction - last) * direction <= 0:
            if should_stop is not None and should_stop():
                return out, "cancelled"
            nxt = image_at(frame + direction)
            step = self.step(prev, nxt, box)
            if not step.ok:
                return out, step.reason
            frame += direction
            box = step.box
            out.append((frame, box))
            prev = nxt
        return out, "reached the end"
