"""MOTChallenge text files: ground truth, detections and tracker results.

Two layouts, both comma separated, frames and ids 1-based:

* 9 columns (MOT16/17 ground truth, our ``gt/gt.txt``):
  ``frame, id, left, top, width, height, flag, class, visibility``
* 10 columns (MOT15 ground truth and results, detections, our ``det/det.txt`` and
  ``results/tracks.txt``): ``frame, id, left, top, width, height, conf, x, y, z``

Every line is validated and an error names the file and line. Values are kept as float64 and
written back in their shortest exact form (an integral value as an integer), so a read-write round
trip keeps every value.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slicetrack.errors import MotFormatError

__all__ = ["MotTable", "read_mot", "write_mot", "GT_COLUMNS", "MOT10_COLUMNS", "format_value"]

GT_COLUMNS = ("frame", "id", "left", "top", "width", "height", "flag", "cls", "visibility")
MOT10_COLUMNS = ("frame", "id", "left", "top", "width", "height", "conf", "x", "y", "z")
_LAYOUTS = {9: GT_COLUMNS, 10: MOT10_COLUMNS}


@dataclass(frozen=True, eq=False)
class MotTable:
    """Rows of one MOT file.

    Attributes
    ----------
    columns : tuple of str
        :data:`GT_COLUMNS` (9) or :data:`MOT10_COLUMNS` (10).
    values : (n, 9) or (n, 10) float64
        One row per line, in file order.
    """

    columns: tuple[str, ...]
    values: np.ndarray

    def __post_init__(self) -> None:
        vals = np.asarray(self.values, dtype=np.float64).reshape(-1, len(self.columns))
        object.__setattr__(self, "values", vals)
        if self.columns not in _LAYOUTS.values():
            raise MotFormatError(f"unknown MOT layout {self.columns}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def gt(cls, frame, ids, boxes, *, flag=1, cls_=1, visibility=1.0) -> "MotTable":
        """A 9-column ground-truth table.

        Parameters
        ----------
        frame, ids : (n,) int
        boxes : (n, 4) float
            ``left, top, width, height`` in MOT's 1-based pixel convention.
        flag, cls_, visibility : scalar or (n,)
            1 = counts / 0 = ignored; class (1 = ingredient); visible fraction.
        """
        frame = np.asarray(frame).reshape(-1)
        n = len(frame)
        cols = [frame, np.asarray(ids).reshape(-1), *np.asarray(boxes, dtype=float).reshape(n, 4).T,
                np.broadcast_to(flag, n), np.broadcast_to(cls_, n), np.broadcast_to(visibility, n)]
        return cls(GT_COLUMNS, np.stack([np.asarray(c, dtype=float) for c in cols], axis=1) if n
                   else np.zeros((0, 9)))

    @classmethod
    def detections(cls, frame, boxes, scores) -> "MotTable":
        """A 10-column detection table: ``frame, -1, box, score, -1, -1, -1``."""
        frame = np.asarray(frame).reshape(-1)
        n = len(frame)
        v = np.full((n, 10), -1.0)
        if n:
            v[:, 0] = frame
            v[:, 2:6] = np.asarray(boxes, dtype=float).reshape(n, 4)
            v[:, 6] = np.asarray(scores, dtype=float).reshape(n)
        return cls(MOT10_COLUMNS, v)

    @classmethod
    def results(cls, frame, ids, boxes, scores=1.0) -> "MotTable":
        """A 10-column tracker-result table: ``frame, id, box, conf, -1, -1, -1``."""
        frame = np.asarray(frame).reshape(-1)
        n = len(frame)
        v = np.full((n, 10), -1.0)
        if n:
            v[:, 0] = frame
            v[:, 1] = np.asarray(ids).reshape(n)
            v[:, 2:6] = np.asarray(boxes, dtype=float).reshape(n, 4)
            v[:, 6] = np.broadcast_to(np.asarray(scores, dtype=float), n)
        return cls(MOT10_COLUMNS, v)

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return len(self.values)

    def column(self, name: str) -> np.ndarray:
        """One column by name (``"frame"``, ``"flag"``, ``"conf"``, ...)."""
        try:
            return self.values[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"{name!r} is not a column of {self.columns}") from None

    @property
    def frame(self) -> np.ndarray:
        """(n,) int64 frame numbers."""
        return self.values[:, 0].astype(np.int64)

    @property
    def ids(self) -> np.ndarray:
        """(n,) int64 track ids (-1 for detections)."""
        return self.values[:, 1].astype(np.int64)

    @property
    def boxes(self) -> np.ndarray:
        """(n, 4) ``left, top, width, height``."""
        return self.values[:, 2:6]

    @property
    def layout(self) -> int:
        """9 or 10."""
        return len(self.columns)

    def select(self, mask: np.ndarray) -> "MotTable":
        """The rows where ``mask`` holds."""
        return MotTable(self.columns, self.values[mask])

    def in_frame(self, frame: int) -> "MotTable":
        """The rows of one frame."""
        return self.select(self.values[:, 0] == frame)

    def sorted(self) -> "MotTable":
        """Rows sorted by frame, then id (the order TrackEval and CVAT write)."""
        order = np.lexsort((self.values[:, 1], self.values[:, 0]))
        return MotTable(self.columns, self.values[order])


def format_value(x: float) -> str:
    """Shortest text that reads back as exactly ``x``; integral values without a decimal point."""
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(float(x))


def read_mot(path: str | Path, *, layout: int | None = None, kind: str = "gt") -> MotTable:
    """Read and validate a MOT text file.

    Parameters
    ----------
    path : str or Path
    layout : {9, 10}, optional
        Required column count; by default taken from the first line (9 or 10).
    kind : {"gt", "det", "results"}
        What the file holds: ground truth and results need ids >= 1, detections have id -1.

    Returns
    -------
    MotTable

    Raises
    ------
    MotFormatError
        Naming the file and line: wrong column count, a non-number, a frame < 1 or not integral,
        a bad id, a negative or non-finite box.
    """
    path = Path(path)
    if not path.exists():
        raise MotFormatError(f"{path}: no such file")
    if kind not in ("gt", "det", "results"):
        raise ValueError(f"kind {kind!r}: expected gt, det or results")
    fast = _read_fast(path, layout, kind)
    if fast is not None:
        return fast
    rows: list[list[float]] = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text:
                continue
            words = [w.strip() for w in text.split(",")]
            if layout is None:
                if len(words) not in _LAYOUTS:
                    raise MotFormatError(f"{path}:{lineno}: {len(words)} columns, a MOT file has 9 or 10")
                layout = len(words)
            if len(words) != layout:
                raise MotFormatError(f"{path}:{lineno}: {len(words)} columns, expected {layout} like line 1")
            try:
                vals = [float(w) for w in words]
            except ValueError:
                bad = next(w for w in words if not _is_float(w))
                raise MotFormatError(f"{path}:{lineno}: not a number: {bad!r}") from None
            if not all(math.isfinite(v) for v in vals):
                raise MotFormatError(f"{path}:{lineno}: non-finite value")
            frame, tid, _, _, w, h = vals[:6]
            if frame < 1 or frame != int(frame):
                raise MotFormatError(f"{path}:{lineno}: frame {words[0]} is not an integer >= 1")
            if tid != int(tid):
                raise MotFormatError(f"{path}:{lineno}: id {words[1]} is not an integer")
            if kind in ("gt", "results") and tid < 1:
                raise MotFormatError(f"{path}:{lineno}: id {words[1]} must be >= 1 in {kind}")
            if w < 0 or h < 0:
                raise MotFormatError(f"{path}:{lineno}: negative box size {words[4]} x {words[5]}")
            rows.append(vals)
    if layout is None:
        layout = 9 if kind == "gt" else 10
    return MotTable(_LAYOUTS[layout], np.asarray(rows, dtype=np.float64).reshape(-1, layout))


def _read_fast(path: Path, layout: int | None, kind: str) -> MotTable | None:
    """numpy's C parser and vectorised checks; None when anything is off (the line-by-line reader
    then finds and names the bad line)."""
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # an empty file warns
            vals = np.loadtxt(path, delimiter=",", dtype=np.float64, ndmin=2)
    except (ValueError, OSError):
        return None
    if vals.size == 0:
        return None
    if vals.shape[1] not in _LAYOUTS or (layout is not None and vals.shape[1] != layout):
        return None
    frame, tid, w, h = vals[:, 0], vals[:, 1], vals[:, 4], vals[:, 5]
    if not np.isfinite(vals).all() or (frame < 1).any() or (frame != np.floor(frame)).any() \
            or (tid != np.floor(tid)).any() or (w < 0).any() or (h < 0).any():
        return None
    if kind in ("gt", "results") and (tid < 1).any():
        return None
    return MotTable(_LAYOUTS[vals.shape[1]], vals)


def write_mot(path: str | Path, table: MotTable) -> Path:
    """Write a table in its layout, atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8", newline="\n") as f:
        for row in table.values:
            f.write(",".join(format_value(x) for x in row))
            f.write("\n")
    os.replace(tmp, path)
    return path


def _is_float(w: str) -> bool:
    try:
        float(w)
        return True
    except ValueError:
        return False
