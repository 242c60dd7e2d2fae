"""The reader interface shared by every point-cloud format.

A reader is opened on a path (the header is parsed and checked at once) and then gives the cloud
either whole (:meth:`CloudReader.read`) or as chunks that share one origin
(:meth:`CloudReader.iter_chunks`), so a cloud larger than memory can be sliced. Formats with a
random-access layout (binary PLY, LAS/LAZ, NPY) stream natively; the others read whole and are cut.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.errors import CloudFormatError, EmptyCloudError

__all__ = ["CloudReader", "DEFAULT_CHUNK_POINTS"]

#: Points per chunk when streaming: 4 M points are 48 MB of float32 xyz.
DEFAULT_CHUNK_POINTS = 4_000_000

#: chunk of :meth:`CloudReader.read_xyz`, smaller: its decoded chunk is the only memory beside the result
XYZ_CHUNK_POINTS = 1 << 18


class CloudReader:
    """Base class of the per-format readers.

    Parameters
    ----------
    path : str or Path
        The file. Missing and empty files are refused here, before any format parsing.

    Attributes
    ----------
    path : Path
    format : str
        Short format name (``"ply"``, ``"pcd"``, ``"las"``, ``"e57"``, ``"text"``, ``"npy"``).
    streams : bool
        Whether :meth:`iter_chunks` reads the file piece by piece (True) or whole (False).
    """

    format = "?"
    streams = False

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise CloudFormatError(f"{self.path}: no such file")
        if self.path.is_dir():
            raise CloudFormatError(f"{self.path}: is a folder, not a point-cloud file")
        if self.path.stat().st_size == 0:
            raise CloudFormatError(f"{self.path}: file is empty")
        self._whole: PointCloud | None = None

    # ------------------------------------------------------------------ interface
    @property
    def count(self) -> int | None:
        """Points stored in the file (before non-finite ones are dropped), when the header says."""
        return None

    def read(self) -> PointCloud:
        """The whole cloud. Raises :class:`EmptyCloudError` if no finite point remains."""
        if self._whole is None:
            if self.streams:
                parts = list(self.iter_chunks())
                cloud = PointCloud.concatenate(parts, source=str(self.path)) if parts else None
            else:
                cloud = self._read_all()
            if cloud is None or len(cloud) == 0:
                dropped = 0 if cloud is None else cloud.dropped
                raise EmptyCloudError(
                    f"{self.path}: no finite point" + (f" ({dropped:,} non-finite dropped)" if dropped else "")
                )
            self._whole = cloud
        return self._whole

    def iter_chunks(self, chunk_points: int = DEFAULT_CHUNK_POINTS, *,
                    xyz_only: bool = False) -> Iterator[PointCloud]:
        """Yield the cloud as consecutive chunks sharing one origin.

        Chunks keep the file's point order, non-finite points dropped, so the running count of the
        points yielded is the index a point has in :meth:`read`'s cloud. The sum of the chunks'
        ``dropped`` is the file's count of dropped points.

        Parameters
        ----------
        chunk_points : int
            Points per chunk (the last one may be shorter).
        xyz_only : bool
            Leave out intensity, colour and extra fields (what slicing needs, at a third of the memory).
        """
        cloud = self.read()
        for start in range(0, len(cloud), chunk_points):
            part = cloud.subset(slice(start, start + chunk_points))
            if xyz_only:
                part = PointCloud(part.xyz, part.origin, source=part.source)
            part.dropped = cloud.dropped if start == 0 else 0
            yield part

    def read_xyz(self, chunk_points: int = XYZ_CHUNK_POINTS) -> PointCloud:
        """The whole cloud's coordinates only, at the cost of one xyz array.

        A streaming reader fills one preallocated (count, 3) float32 array chunk by chunk (no
        attribute is decoded into memory, no concatenation copy); the others read whole.
        """
        if not self.streams or self.count is None:
            whole = self.read()
            return PointCloud(whole.xyz, whole.origin, dropped=whole.dropped, source=whole.source)
        xyz = np.empty((self.count, 3), dtype=np.float32)
        n, dropped, origin = 0, 0, np.zeros(3)
        for part in self.iter_chunks(chunk_points, xyz_only=True):
            xyz[n:n + len(part)] = part.xyz
            n += len(part)
            dropped += part.dropped
            origin = part.origin
        if n == 0:
            raise EmptyCloudError(f"{self.path}: no finite point"
                                  + (f" ({dropped:,} non-finite dropped)" if dropped else ""))
        return PointCloud(xyz[:n], origin, dropped=dropped, source=str(self.path))

    def _read_all(self) -> PointCloud:  # pragma: no cover - every subclass overrides one of the two
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers for subclasses
    def _fail(self, problem: str) -> CloudFormatError:
        return CloudFormatError(f"{self.path}: {problem}")

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r})"

