"""Turning a file's named per-point columns into a :class:`PointCloud`.

Every reader ends up with columns by name (``x``, ``y``, ``z``, ``intensity``, ``red``, ...); the
conventions for which name means what live here, once.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.errors import CloudFormatError

__all__ = ["cloud_from_columns", "to_uint8_colour", "INTENSITY_NAMES", "COLOUR_NAMES"]

#: Column names read as intensity, in order of preference (lower case).
INTENSITY_NAMES = ("intensity", "scalar_intensity", "reflectance", "i", "scalar_reflectance")

#: Triples of column names read as colour, in order of preference (lower case).
COLOUR_NAMES = (
    ("red", "green", "blue"),
    ("r", "g", "b"),
    ("diffuse_red", "diffuse_green", "diffuse_blue"),
    ("colorred", "colorgreen", "colorblue"),
)


def to_uint8_colour(channels: np.ndarray) -> np.ndarray:
    """Colour as uint8, whatever its storage; the rule is decided on all channels together.

    uint8 stays. Integers above 255 anywhere are 16-bit colour (LAS, E57) and are shifted down by 8
    bits. Floats that are all within [0, 1] and not all integral are unit colour and are scaled by
    255. Anything else is rounded and clipped to 0..255.

    Parameters
    ----------
    channels : (N,) or (N, 3) array
    """
    c = np.asarray(channels)
    if c.dtype == np.uint8:
        return c
    if np.issubdtype(c.dtype, np.integer):
        if c.size and int(c.max()) > 255:
            return (np.clip(c, 0, 65535).astype(np.uint32) >> 8).astype(np.uint8)
        return np.clip(c, 0, 255).astype(np.uint8)
    c = np.nan_to_num(c.astype(np.float64))
    if c.size and c.max() <= 1.0 and c.min() >= 0.0 and not np.all(c == np.round(c)):
        c = c * 255.0
    return np.clip(c, 0, 255).round().astype(np.uint8)


def cloud_from_columns(
    columns: Mapping[str, np.ndarray],
    *,
    path: str,
    origin: np.ndarray | None = None,
    dropped: int = 0,
) -> PointCloud:
    """Build a cloud from named columns, dropping points with a non-finite coordinate.

    Parameters
    ----------
    columns : mapping of str to (N,) or (N, k) arrays
        The file's per-point properties by name; must include ``x``, ``y`` and ``z`` (any case).
    path : str
        The file, for messages and ``PointCloud.source``.
    origin : (3,) array_like, optional
        Fixed origin (streaming readers fix it on the first chunk); chosen from the bounds otherwise.
    dropped : int
        Points already dropped by the format itself (scanner-invalid points).
    """
    lower = {name.lower(): name for name in columns}
    try:
        xyz_names = [lower["x"], lower["y"], lower["z"]]
    except KeyError:
        raise CloudFormatError(
            f"{path}: no x, y, z coordinates among the fields {list(columns)}"
        ) from None
    used = set(xyz_names)
    pts = np.stack([np.asarray(columns[n], dtype=np.float64) for n in xyz_names], axis=1)

    intensity = None
    for cand in INTENSITY_NAMES:
        if cand in lower:
            intensity = np.asarray(columns[lower[cand]], dtype=np.float32)
            used.add(lower[cand])
            break
    rgb = None
    for triple in COLOUR_NAMES:
        if all(c in lower for c in triple):
            names = [lower[c] for c in triple]
            rgb = to_uint8_colour(np.stack([np.asarray(columns[n]) for n in names], axis=1))
            used.update(names)
            break
    fields = {name: np.asarray(values) for name, values in columns.items() if name not in used}
    return PointCloud.from_absolute(
        pts, origin=origin, intensity=intensity, rgb=rgb, fields=fields, source=path, dropped=dropped
    )
