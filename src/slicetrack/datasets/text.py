"""Delimited text clouds: ``.xyz``, ``.txt``, ``.csv``, ``.pts``.

The delimiter (comma, semicolon, tab or spaces) is sniffed from the first data line. A first line
with non-numeric words is a header naming the columns; without one the columns are read by count:
3 ``x y z``, 4 ``x y z intensity``, 6 ``x y z r g b``, 7 ``x y z intensity r g b``, anything else
``x y z`` plus ``col3, col4, ...``. A ``.pts`` file's leading point-count line is skipped.
"""

from __future__ import annotations

import io
import re

import numpy as np

from slicetrack.datasets.columns import cloud_from_columns
from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.datasets.reader import CloudReader

__all__ = ["TextReader"]

_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.IGNORECASE)
_BY_COUNT = {
    3: ["x", "y", "z"],
    4: ["x", "y", "z", "intensity"],
    6: ["x", "y", "z", "red", "green", "blue"],
    7: ["x", "y", "z", "intensity", "red", "green", "blue"],
}


class TextReader(CloudReader):
    """Reader of delimited text point files."""

    format = "text"

    def _read_all(self) -> PointCloud:
        try:
            text = self.path.read_text(encoding="utf-8", errors="strict")
        except UnicodeDecodeError:
            raise self._fail("not a text point file (binary content)") from None
        lines = [(k, ln) for k, ln in enumerate(text.splitlines(), start=1)
                 if ln.strip() and not ln.lstrip().startswith(("#", "//"))]
        if not lines:
            raise self._fail("no point lines")
        first = lines[0][1]
        delim = _sniff(first)
        names = None
        words = _split(first, delim)
        if not all(_NUMBER.match(w) for w in words):
            names = [w.strip().strip('"').lstrip("/").strip() for w in words]
            lines = lines[1:]
        elif self.path.suffix.lower() == ".pts" and len(words) == 1 and len(lines) > 1:
            lines = lines[1:]  # Leica PTS: the first line is the point count
        if not lines:
            raise self._fail("a header line but no point lines")
        width = len(_split(lines[0][1], delim))
        body = "\n".join(ln for _, ln in lines)
        try:  # numpy's C parser first; the slow line-by-line check only to name a bad line
            table = np.loadtxt(io.StringIO(body), dtype=np.float64,
                               delimiter=None if delim == " " else delim, ndmin=2)
        except ValueError:
            table = None
        if table is None or table.shape != (len(lines), width):
            self._raise_bad_line(lines, delim, width)
        if names is None:
            if width < 3:
                raise self._fail(f"{width} values per line, need at least x y z")
            names = _BY_COUNT.get(width, ["x", "y", "z"] + [f"col{j}" for j in range(3, width)])
        elif len(names) != width:
            raise self._fail(f"header names {len(names)} columns, the lines hold {width}")
        cols = {name: table[:, j] for j, name in enumerate(names)}
        return cloud_from_columns(cols, path=str(self.path))

    def _raise_bad_line(self, lines: list[tuple[int, str]], delim: str, width: int) -> None:
        for k, ln in lines:
            row = _split(ln, delim)
            if len(row) != width:
                raise self._fail(f"line {k}: {len(row)} values, expected {width}")
            bad = [w for w in row if not _NUMBER.match(w)]
            if bad:
                raise self._fail(f"line {k}: not a number: {bad[0]!r}")
        raise self._fail("malformed point lines")


def _sniff(line: str) -> str:
    for d in (",", ";", "\t"):
        if d in line:
            return d
    return " "


def _split(line: str, delim: str) -> list[str]:
    return line.split() if delim == " " else [w.strip() for w in line.split(delim)]
