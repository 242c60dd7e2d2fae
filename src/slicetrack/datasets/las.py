"""LAS and LAZ through laspy (LAZ decoded by lazrs), streamed in chunks.

Coordinates honour the header's scale and offset: a point is ``X * scale + offset``, computed as
``X * scale + (offset - origin)`` in float64 so large (UTM) offsets lose nothing. Colour is 16 bit in
LAS and becomes 8 bit. Kept as extra fields: classification, return number and count, GPS time and
every extra-bytes dimension.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from slicetrack.datasets.columns import to_uint8_colour
from slicetrack.datasets.pointcloud import PointCloud, choose_origin
from slicetrack.datasets.reader import DEFAULT_CHUNK_POINTS, CloudReader

__all__ = ["LasReader"]

_KEPT = ("classification", "return_number", "number_of_returns", "gps_time")


class LasReader(CloudReader):
    """Reader of ``.las`` and ``.laz`` files."""

    format = "las"
    streams = True

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        import laspy

        try:
            with laspy.open(self.path) as f:
                self._header = f.header
        except Exception as exc:  # laspy raises several unrelated types for bad files
            raise self._fail(f"not a readable LAS/LAZ file ({exc})") from None
        h = self._header
        self._origin = choose_origin(np.asarray(h.mins, float), np.asarray(h.maxs, float))
        dims = set(h.point_format.dimension_names)
        self._has_rgb = {"red", "green", "blue"} <= dims
        self._extra = [d for d in _KEPT if d in dims] + list(h.point_format.extra_dimension_names)

    @property
    def count(self) -> int:
        return int(self._header.point_count)

    def iter_chunks(self, chunk_points: int = DEFAULT_CHUNK_POINTS, *,
                    xyz_only: bool = False) -> Iterator[PointCloud]:
        import laspy

        h = self._header
        scale = np.asarray(h.scales, dtype=np.float64)
        shift = np.asarray(h.offsets, dtype=np.float64) - self._origin
        seen = 0
        try:
            with laspy.open(self.path) as f:
                for rec in f.chunk_iterator(chunk_points):
                    n = len(rec)
                    seen += n
                    xyz = np.empty((n, 3), dtype=np.float64)
                    xyz[:, 0] = np.asarray(rec.X, dtype=np.float64) * scale[0] + shift[0]
                    xyz[:, 1] = np.asarray(rec.Y, dtype=np.float64) * scale[1] + shift[1]
                    xyz[:, 2] = np.asarray(rec.Z, dtype=np.float64) * scale[2] + shift[2]
                    intensity = rgb = None
                    fields: dict[str, np.ndarray] = {}
                    if not xyz_only:
                        intensity = np.asarray(rec.intensity, dtype=np.float32)
                        if self._has_rgb:
                            rgb = to_uint8_colour(np.stack([np.asarray(rec[c]) for c in ("red", "green", "blue")],
                                                           axis=1))
                        fields = {d: np.array(rec[d]) for d in self._extra}
                    # xyz is already relative to the origin: build with a zero origin, then name it
                    cloud = PointCloud.from_absolute(xyz, origin=np.zeros(3), intensity=intensity, rgb=rgb,
                                                     fields=fields, source=str(self.path))
                    cloud.origin = self._origin.copy()
                    yield cloud
        except Exception as exc:  # laspy/lazrs raise assorted types on damaged data
            raise self._fail(f"truncated or corrupt after {seen:,} of {self.count:,} points ({exc})") from None
        if seen < self.count:
            raise self._fail(f"truncated: header announces {self.count:,} points, the file holds {seen:,}")
