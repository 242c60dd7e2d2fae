"""NumPy ``.npy`` clouds: an (N, >=3) float array (xyz first) or a structured array with x, y, z.

Read through a memory map, so it streams. The writer stores a structured array with every
attribute, or a plain (N, 3) float64 array with ``plain=True``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from slicetrack.datasets.columns import cloud_from_columns
from slicetrack.datasets.pointcloud import PointCloud, sampled_origin
from slicetrack.datasets.reader import DEFAULT_CHUNK_POINTS, CloudReader

__all__ = ["NpyReader", "write_npy"]


class NpyReader(CloudReader):
    """Reader of ``.npy`` files."""

    format = "npy"
    streams = True

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        try:
            self._arr = np.load(self.path, mmap_mode="r", allow_pickle=False)
        except ValueError as exc:
            raise self._fail(f"not a readable .npy array ({exc})") from None
        except OSError as exc:
            raise self._fail(f"not a .npy file ({exc})") from None
        a = self._arr
        if a.dtype.names is not None:
            if a.ndim != 1 or not {"x", "y", "z"} <= {n.lower() for n in a.dtype.names}:
                raise self._fail(f"structured array without x, y, z fields ({a.dtype.names})")
        elif a.ndim != 2 or a.shape[1] < 3 or a.dtype.kind not in "fiu":
            raise self._fail(f"expected an (N, 3+) numeric array, got shape {a.shape} of {a.dtype}")

    @property
    def count(self) -> int:
        return int(self._arr.shape[0])

    def _columns(self, part: np.ndarray, xyz_only: bool) -> dict[str, np.ndarray]:
        if part.dtype.names is not None:
            return {n: np.asarray(part[n]) for n in part.dtype.names
                    if not xyz_only or n.lower() in ("x", "y", "z")}
        cols = {"x": part[:, 0], "y": part[:, 1], "z": part[:, 2]}
        if not xyz_only:
            cols.update({f"col{j}": np.asarray(part[:, j]) for j in range(3, part.shape[1])})
        return cols

    def iter_chunks(self, chunk_points: int = DEFAULT_CHUNK_POINTS, *,
                    xyz_only: bool = False) -> Iterator[PointCloud]:
        a = self._arr
        if a.dtype.names is not None:
            lower = {n.lower(): n for n in a.dtype.names}
            origin = sampled_origin(*(a[lower[k]] for k in "xyz"))
        else:
            origin = sampled_origin(a[:, 0], a[:, 1], a[:, 2])
        for start in range(0, self.count, chunk_points):
            cols = self._columns(self._arr[start:start + chunk_points], xyz_only)
            yield cloud_from_columns(cols, path=str(self.path), origin=origin)


def write_npy(path: str | Path, cloud: PointCloud, *, plain: bool = False) -> Path:
    """Write a cloud as ``.npy``.

    Parameters
    ----------
    path : str or Path
    cloud : PointCloud
    plain : bool
        Write an (N, 3) float64 array of absolute coordinates only; by default a structured array
        with x, y, z (float64), intensity, red/green/blue and every 1-D field.

    Returns
    -------
    Path
    """
    path = Path(path)
    xyz = cloud.absolute()
    if plain:
        arr = xyz
    else:
        spec = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
        if cloud.intensity is not None:
            spec.append(("intensity", "<f4"))
        if cloud.rgb is not None:
            spec += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        one_d = {k: v for k, v in cloud.fields.items() if v.ndim == 1}
        spec += [(k, v.dtype.str) for k, v in one_d.items()]
        arr = np.empty(len(cloud), dtype=spec)
        arr["x"], arr["y"], arr["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        if cloud.intensity is not None:
            arr["intensity"] = cloud.intensity
        if cloud.rgb is not None:
            arr["red"], arr["green"], arr["blue"] = cloud.rgb.T
        for k, v in one_d.items():
            arr[k] = v
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npy")
    np.save(tmp, arr, allow_pickle=False)
    os.replace(tmp, path)
    return path
