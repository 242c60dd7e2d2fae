"""Slice images for the view: an LRU cache with background prefetch of the neighbouring frames.

Qt-free (the window turns arrays into pixmaps), so frame switching is a dictionary look-up once the
neighbours have been read; decoding runs on a thread pool (OpenCV releases the GIL).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from slicetrack.datasets.sequence import SequenceFolder

__all__ = ["FrameCache"]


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
        self._frames: OrderedDict[int, np.ndarray] = OrderedDict()
        self._pending: dict[int, Future] = {}
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="frames")

    def _load(self, frame: int) -> np.ndarray:
        img = self.folder.read_image(frame)
        with self._lock:
            self._frames[frame] = img
            self._frames.move_to_end(frame)
            while len(self._frames) > self.capacity:
                self._frames.popitem(last=False)
            self._pending.pop(frame, None)
        return img

    def get(self, frame: int) -> np.ndarray:
        """The image of ``frame`` (read now if neither cached nor being read), then prefetch around it."""
        with self._lock:
            img = self._frames.get(frame)
            if img is not None:
                self._frames.move_to_end(frame)
            fut = self._pending.get(frame)
        if img is None:
            img = fut.result() if fut is not None else self._load(frame)
        self._prefetch(frame)
        return img

    def _prefetch(self, frame: int) -> None:
        n = self.folder.frames
        for k in range(1, self.prefetch + 1):
            for f in (frame + k, frame - k):
                if 1 <= f <= n:
                    with self._lock:
                        if f in self._frames or f in self._pending:
                            continue
                        self._pending[f] = self._pool.submit(self._load, f)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
