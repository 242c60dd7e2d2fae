"""Training examples for the detector: features of positive and negative windows.

From a patch folder (``slicetrack synth patches``: each patch image is its own window) and from
labelled sequences (synthetic truth or gt saved by the annotation app: counting gt boxes are
positives, scanning windows far from every gt box are negatives).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from slicetrack.datasets.sequence import SequenceFolder
from slicetrack.detection.hog import CHANNELS, channels
from slicetrack.detection.parts import PartLayout
from slicetrack.detection.tiles import window_descriptors
from slicetrack.detection.windows import WindowParams, feature_crop, grow_windows, occupancy_integral, \
    region_windows, window_counts
from slicetrack.errors import ModelError, SequenceError
from slicetrack.geometry.boxes import iou_matrix

__all__ = ["Examples", "patch_examples", "frame_examples", "frame_truth", "read_patch_meta", "window_crop_features"]


@dataclass(eq=False)
class Examples:
    """Feature arrays of windows, one row each."""

    root: np.ndarray
    fine: np.ndarray
    fern: np.ndarray
    windows: np.ndarray
    label: np.ndarray       # 1 ingredient, 0 not
    variant: np.ndarray     # 1 variant, 0 invariant (positives only; 0 for negatives)
    occupancy: np.ndarray   # share of the window's pixels that are occupied

    def __len__(self) -> int:
        return len(self.label)

    @staticmethod
    def join(parts: list["Examples"]) -> "Examples":
        parts = [p for p in parts if len(p)]
        if not parts:
            raise ModelError("no training example")
        return Examples(*(np.concatenate([getattr(p, k) for p in parts]) for k in
                          ("root", "fine", "fern", "windows", "label", "variant", "occupancy")))

    def subset(self, idx) -> "Examples":
        return Examples(self.root[idx], self.fine[idx], self.fern[idx], self.windows[idx], self.label[idx],
                        self.variant[idx], self.occupancy[idx])


def _features(img: np.ndarray, windows: np.ndarray, layout: PartLayout, fern_size: int, context: float,
              offset: tuple[int, int] = (0, 0)) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Features of windows as the cascade computes them: on the windows grown by ``context``."""
    seen = grow_windows(windows, context)
    root, fine, fern = window_descriptors(channels(img), seen, layout, fern_size, offset=offset)
    own = np.asarray(windows, float).copy()
    own[:, 0] -= offset[0]
    own[:, 1] -= offset[1]
    occupancy = window_counts(occupancy_integral(img), own) / (own[:, 2] * own[:, 3])
    return root, fine, fern, occupancy


def _empty(layout: PartLayout, fern_size: int) -> Examples:
    fr, fc = layout.fine
    s = layout.max_shift
    return Examples(np.zeros((0, *layout.root, CHANNELS), np.float32),
                    np.zeros((0, fr + 2 * s, fc + 2 * s, CHANNELS), np.float32),
                    np.zeros((0, fern_size, fern_size), np.float32), np.zeros((0, 4)), np.zeros(0, int),
                    np.zeros(0, int), np.zeros(0))


def window_crop_features(image: np.ndarray, windows: np.ndarray, layout: PartLayout, fern_size: int = 15, *,
                         context: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Features of a few windows of a large slice, each from a crop around it (its context and a
    third of its size on every side for the parts' padding), never from integrals of the whole slice."""
    img = np.asarray(image)
    wins = np.asarray(windows, float).reshape(-1, 4)
    crops = [feature_crop(win[None], img.shape, pad=context + 1 / 3) for win in wins]
    if sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in crops) > img.size:   # large windows: one pass
        return _features(img, wins, layout, fern_size, context)
    out = [_features(img[y0:y1, x0:x1], win[None], layout, fern_size, context, offset=(x0, y0))
           for win, (x0, y0, x1, y1) in zip(wins, crops)]
    return tuple(np.concatenate([o[k] for o in out]) for k in range(4))


def read_patch_meta(patch_dir: str | Path) -> dict:
    """``patches.json`` of a patch folder (its pixel and grey mapping)."""
    p = Path(patch_dir) / "patches.json"
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelError(f"{p}: no such file (not a patch folder)") from None
    except json.JSONDecodeError as exc:
        raise ModelError(f"{p}: corrupt ({exc})") from None


def patch_examples(patch_dir: str | Path, layout: PartLayout, *, fern_size: int = 15,
                   context: float = 0.0) -> Examples:
    """Every patch of a folder as one window covering the whole patch image."""
    patch_dir = Path(patch_dir)
    index = patch_dir / "index.csv"
    if not index.exists():
        raise ModelError(f"{index}: no such file (not a patch folder)")
    roots, fines, ferns, wins, labels, variants, occs = [], [], [], [], [], [], []
    with open(index, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            img = cv2.imread(str(patch_dir / "img" / row["file"]), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise ModelError(f"{patch_dir / 'img' / row['file']}: missing or unreadable patch")
            h, w = img.shape
            window = np.array([[1.0, 1.0, w, h]])
            r, fi, fe, oc = _features(img, window, layout, fern_size, context)
            occs.append(oc)
            roots.append(r)
            fines.append(fi)
            ferns.append(fe)
            wins.append(window)
            labels.append(0 if row["label"] == "negative" else 1)
            variants.append(1 if row["label"] == "variant" else 0)
    if not labels:
        raise ModelError(f"{index}: no patch")
    return Examples(np.concatenate(roots), np.concatenate(fines), np.concatenate(ferns), np.concatenate(wins),
                    np.asarray(labels), np.asarray(variants), np.concatenate(occs))


def frame_truth(folder: SequenceFolder) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per frame: gt boxes, their flags and whether each is variant."""
    if not folder.has_gt():
        raise SequenceError(f"{folder.path}: no gt/gt.txt to train or evaluate on")
    gt = folder.read_gt()
    orient = {t.id: t.orientation for t in folder.read_tracks()} if (folder.path / "gt" / "tracks.csv").exists() \
        else {}
    out = {}
    for f in np.unique(gt.frame):
        rows = gt.in_frame(int(f))
        variant = np.array([orient.get(int(i)) == "variant" for i in rows.ids])
        out[int(f)] = (rows.boxes, rows.column("flag"), variant)
    return out


def frame_examples(image: np.ndarray, truth: tuple[np.ndarray, np.ndarray, np.ndarray], layout: PartLayout,
                   windows: WindowParams, rng: np.random.Generator, *, negatives: int = 40,
                   fern_size: int = 15, extra_negatives: np.ndarray | None = None) -> Examples:
    """Counting gt boxes of a slice as positives, a sample of far-away windows as negatives."""
    boxes, flags, variant = truth
    pos = boxes[flags == 1]
    pos_var = variant[flags == 1]
    neg_parts = []
    for (x0, y0, x1, y1), wins in region_windows(image, windows):
        if len(boxes):
            far = iou_matrix(wins, boxes).max(axis=1) < 0.5
            wins = wins[far]
        neg_parts.append(wins)
    neg = np.concatenate(neg_parts) if neg_parts else np.zeros((0, 4))
    if len(neg) > negatives:
        neg = neg[rng.choice(len(neg), negatives, replace=False)]
    if extra_negatives is not None and len(extra_negatives):
        neg = np.concatenate([neg, extra_negatives])
    all_w = np.concatenate([pos, neg]) if len(pos) or len(neg) else np.zeros((0, 4))
    if not len(all_w):
        return _empty(layout, fern_size)
    r, fi, fe, oc = window_crop_features(image, all_w, layout, fern_size, context=windows.context)
    labels = np.r_[np.ones(len(pos), int), np.zeros(len(neg), int)]
    var = np.r_[pos_var.astype(int), np.zeros(len(neg), int)]
    return Examples(r, fi, fe, all_w, labels, var, oc)
