"""Slice images for the view: an LRU cache with background prefetch of the neighbouring frames.

Qt-free (the window turns arrays into pixmaps), so frame switching is a dictionary look-up once the
neighbours have been read. Decoding and the max pooling the zoomed-out view shows both run on a
thread pool (OpenCV releases the GIL), ahead of the frame being asked for.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor

import cv2
import numpy as np

from slicetrack.datasets.sequence import SequenceFolder

__all__ = ["FrameCache", "max_pool"]


def max_pool(img: np.ndarray, k: int) -> np.ndarray:
    """The maximum of each k x k block (so single-point rings survive being shown smaller)."""
    if k <= 1:
        return img
    # dilate with the kernel anchored at its corner, then keep every k-th pixel
    return cv2.dilate(img, np.ones((k, k), np.uint8), anchor=(0, 0))[::k, ::k].copy()


class FrameCache:
    """Decoded frames of one sequence.

    Parameters
    ----------
    folder : SequenceFolder
    capacity : int
        Frames kept decoded.
    prefetch : int
        Frames read ahead on each side of the one asked for.
    """

    def __init__(self, folder: SequenceFolder, *, capacity: int = 48, prefetch: int = 4) -> None:
        self.folder = folder
        self.capacity = capacity
        self.prefetch = prefetch
        self._frames: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._pending: dict[tuple[int, int], Future] = {}
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="frames")
        self._last_k = 1

    def _load(self, frame: int, k: int) -> np.ndarray:
        with self._lock:
            raw = self._frames.get((frame, 1))
        if raw is None:
            raw = self.folder.read_image(frame)
        img = max_pool(raw, k)
        with self._lock:
            for key, value in (((frame, 1), raw), ((frame, k), img)):
                self._frames[key] = value
                self._frames.move_to_end(key)
            while len(self._frames) > self.capacity:
                self._frames.popitem(last=False)
            self._pending.pop((frame, k), None)
        return img

    def get(self, frame: int, pool: int = 1) -> np.ndarray:
        """The image of ``frame`` max-pooled by ``pool`` (read now if neither cached nor being read),
        then prefetch its neighbours at the same pooling."""
        key = (frame, int(pool))
        with self._lock:
            img = self._frames.get(key)
            if img is not None:
                self._frames.move_to_end(key)
            fut = self._pending.get(key)
        if img is None:
            img = fut.result() if fut is not None else self._load(frame, key[1])
        self._last_k = key[1]
        self._prefetch(frame, key[1])
        return img

    def _prefetch(self, frame: int, k: int) -> None:
        n = self.folder.frames
        with self._lock:   # after a jump, reads queued for the old neighbourhood only compete: drop them
            for key, fut in list(self._pending.items()):
                if (abs(key[0] - frame) > self.prefetch or key[1] != k) and fut.cancel():
                    del self._pending[key]
        for d in range(1, self.prefetch + 1):
            for f in (frame + d, frame - d):
                if 1 <= f <= n:
                    with self._lock:
                        if (f, k) in self._frames or (f, k) in self._pending:
                            continue
                        self._pending[(f, k)] = self._pool.submit(self._load, f, k)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
