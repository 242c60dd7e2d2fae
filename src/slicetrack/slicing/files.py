"""Slicing a point-cloud file into a sequence folder: the work of ``slicetrack slice``."""

from __future__ import annotations

import os
from dataclasses import replace
from collections.abc import Callable
from pathlib import Path

from slicetrack.datasets.clouds import open_cloud
from slicetrack.datasets.hashing import file_hash
from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.datasets.reader import DEFAULT_CHUNK_POINTS
from slicetrack.slicing.output import check_target, write_sequence
from slicetrack.slicing.params import SliceParams
from slicetrack.slicing.slicer import SliceResult, slice_chunks

__all__ = ["slice_file", "available_memory", "STAGE_NAMES"]

#: What each ``progress(stage, ...)`` stage of slicing is called where people read it.
STAGE_NAMES = {"read": "reading", "bounds": "bounds", "count": "counting", "fill": "slicing",
               "write": "writing frames"}


def available_memory() -> int:
    """Bytes of memory available to a new allocation (``MemAvailable``), or 4 GiB when unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 4 << 30


def slice_file(
    path: str | Path,
    out: str | Path,
    *,
    params: SliceParams | None = None,
    chunk_points: int | None = None,
    name: str | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    extras: Callable[[Path, SliceResult], None] | None = None,
    cloud: PointCloud | None = None,
) -> tuple[Path, SliceResult]:
    """Slice the cloud in ``path`` and write the sequence folder ``out``.

    Parameters
    ----------
    path : str or Path
        Any format :func:`slicetrack.datasets.clouds.open_cloud` reads.
    out : str or Path
        Sequence folder to write (see :func:`slicetrack.slicing.output.write_sequence`).
    params : SliceParams, optional
    chunk_points : int, optional
        Stream the file in chunks of this many points. By default a streaming format is streamed
        when its xyz would take more than a quarter of the available memory, and read whole
        otherwise, coordinates only (one read instead of three).
    name : str, optional
        Sequence name.
    progress : callable, optional
        ``progress(stage, done, total)`` for the stages read, bounds, count, fill, write.
    extras : callable, optional
        ``extras(staged_folder, result)`` adds files to the sequence before it lands.
    cloud : PointCloud, optional
        The file's points already read (by ``read_xyz``), so they are not read again.

    Returns
    -------
    (Path, SliceResult)
    """
    params = params or SliceParams()
    reader = open_cloud(path)
    digest = file_hash(path)
    check_target(out, source_hash=digest, params=params)  # refuse a clashing folder before the work
    n = reader.count
    stream = reader.streams and (
        chunk_points is not None or (n is not None and n * 12 * 4 > available_memory()))
    step = chunk_points or DEFAULT_CHUNK_POINTS
    if cloud is not None:
        chunks = lambda: (cloud,)  # noqa: E731
        total = len(cloud)
    elif stream:
        chunks = lambda: reader.iter_chunks(step, xyz_only=True)  # noqa: E731
        total = n
    else:
        if progress:
            progress("read", 0, 1)
        cloud = reader.read_xyz(step)
        if progress:
            progress("read", 1, 1)
        chunks = lambda: (cloud,)  # noqa: E731
        total = len(cloud)
    result = slice_chunks(chunks, params=params, progress=progress, total=total,
                          source={"path": os.path.abspath(path), "format": reader.format})
    result = replace(result, mapping=replace(result.mapping, source={**result.mapping.source, "hash": digest}))
    write_sequence(result, out, name=name, progress=progress,
                   extras=None if extras is None else (lambda stage: extras(stage, result)))
    return Path(out), result

