"""ASTM E57 through pye57 (libE57Format): every scan, each with its pose applied.

Points the scanner marked invalid (``cartesianInvalidState``) are dropped and counted like
non-finite ones. Intensity and colour are kept when every scan has them; row and column indices of
structured scans become the extra fields ``row`` and ``column``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slicetrack.datasets.columns import to_uint8_colour
from slicetrack.datasets.pointcloud import PointCloud, choose_origin
from slicetrack.datasets.reader import CloudReader

__all__ = ["E57Reader"]


class E57Reader(CloudReader):
    """Reader of ``.e57`` files."""

    format = "e57"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        import pye57

        with open(self.path, "rb") as f:
            if f.read(8) != b"ASTM-E57":
                raise self._fail("not an E57 file (no 'ASTM-E57' signature)")
        try:
            self._e57 = pye57.E57(str(self.path))
            self.scan_count = self._e57.scan_count
            self._counts = [self._e57.get_header(i).point_count for i in range(self.scan_count)]
        except Exception as exc:  # libE57 raises its own exception types
            raise self._fail(f"unreadable E57 ({exc})") from None

    @property
    def count(self) -> int:
        return int(sum(self._counts))

    def _read_all(self) -> PointCloud:
        parts = []
        for i in range(self.scan_count):
            try:
                data = self._e57.read_scan(i, intensity=True, colors=True, row_column=True,
                                           transform=True, ignore_missing_fields=True)
            except Exception as exc:
                raise self._fail(f"scan {i}: unreadable ({exc})") from None
            xyz = np.stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]], axis=1)
            invalid = self._counts[i] - len(xyz)
            intensity = data.get("intensity")
            rgb = None
            if all(k in data for k in ("colorRed", "colorGreen", "colorBlue")):
                rgb = to_uint8_colour(np.stack([data[k] for k in ("colorRed", "colorGreen", "colorBlue")], axis=1))
            fields = {}
            if "rowIndex" in data and "columnIndex" in data:
                fields = {"row": np.asarray(data["rowIndex"], dtype=np.int32),
                          "column": np.asarray(data["columnIndex"], dtype=np.int32)}
            parts.append((xyz, intensity, rgb, fields, invalid))
        if not parts:
            raise self._fail("E57 file holds no scan")
        # one origin for every scan, from their common bounds; PointCloud.concatenate joins the rest
        finite = [x[np.isfinite(x).all(axis=1)] for x, *_ in parts]
        finite = [x for x in finite if len(x)]
        origin = choose_origin(np.min([x.min(axis=0) for x in finite], axis=0),
                               np.max([x.max(axis=0) for x in finite], axis=0)) if finite else np.zeros(3)
        clouds = [PointCloud.from_absolute(x, origin=origin, intensity=i, rgb=c, fields=f, dropped=d,
                                           source=str(self.path)) for x, i, c, f, d in parts]
        return PointCloud.concatenate(clouds, source=str(self.path))
