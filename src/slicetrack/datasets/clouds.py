"""One entry point for every point-cloud format: pick the reader by suffix, read, write.

>>> cloud = read_cloud("scan.laz")                # whole, as a PointCloud
>>> for chunk in open_cloud("big.ply").iter_chunks(4_000_000, xyz_only=True): ...
"""

from __future__ import annotations

from pathlib import Path

from slicetrack.datasets.e57 import E57Reader
from slicetrack.datasets.las import LasReader
from slicetrack.datasets.npy import NpyReader, write_npy
from slicetrack.datasets.pcd import PcdReader
from slicetrack.datasets.ply import PlyReader, write_ply
from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.datasets.reader import CloudReader
from slicetrack.datasets.text import TextReader
from slicetrack.errors import CloudFormatError

__all__ = ["open_cloud", "read_cloud", "write_cloud", "READERS", "WRITERS"]

#: Suffix (lower case) to reader class.
READERS: dict[str, type[CloudReader]] = {
    ".ply": PlyReader,
    ".pcd": PcdReader,
    ".las": LasReader,
    ".laz": LasReader,
    ".e57": E57Reader,
    ".xyz": TextReader,
    ".txt": TextReader,
    ".csv": TextReader,
    ".pts": TextReader,
    ".npy": NpyReader,
}

#: Suffix to writer function ``writer(path, cloud) -> Path``.
WRITERS = {".ply": write_ply, ".npy": write_npy}


def open_cloud(path: str | Path) -> CloudReader:
    """Open a point-cloud file, checking its header.

    Raises
    ------
    CloudFormatError
        Missing, empty or malformed file, or a suffix no reader knows.
    """
    path = Path(path)
    if not path.exists():
        raise CloudFormatError(f"{path}: no such file")
    reader = READERS.get(path.suffix.lower())
    if reader is None:
        known = ", ".join(sorted(READERS))
        raise CloudFormatError(f"{path}: unknown point-cloud format {path.suffix or '(no suffix)'!r} "
                               f"(known: {known})")
    return reader(path)


def read_cloud(path: str | Path) -> PointCloud:
    """Read a whole point cloud (any format of :data:`READERS`)."""
    return open_cloud(path).read()


def write_cloud(path: str | Path, cloud: PointCloud) -> Path:
    """Write a cloud as binary PLY or NPY, chosen by suffix."""
    path = Path(path)
    writer = WRITERS.get(path.suffix.lower())
    if writer is None:
        raise CloudFormatError(f"{path}: cannot write {path.suffix or '(no suffix)'!r} "
                               f"(writable: {', '.join(sorted(WRITERS))})")
    return writer(path, cloud)
