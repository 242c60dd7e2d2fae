"""The one in-memory point-cloud type every reader returns.

Coordinates are metres. Work arrays are float32 relative to a float64 ``origin`` so that clouds with
large offsets (UTM) keep millimetre precision; :meth:`PointCloud.absolute` gives them back in the
input's coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slicetrack.errors import EmptyCloudError, ParameterError

__all__ = ["PointCloud", "choose_origin", "sampled_origin", "ORIGIN_THRESHOLD"]

#: Clouds whose coordinates all lie within this many metres of 0 keep ``origin = 0``; float32 still
#: resolves 0.06 mm there. Beyond it the origin is the whole-metre floor of the cloud's minimum corner.
ORIGIN_THRESHOLD = 1000.0


def choose_origin(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The origin the readers use for a cloud whose absolute bounds are ``lo`` and ``hi``.

    Parameters
    ----------
    lo, hi : (3,) float64
        Minimum and maximum corner of the cloud (or of its first chunk when streaming).

    Returns
    -------
    (3,) float64
        Zeros when every coordinate is within :data:`ORIGIN_THRESHOLD` of 0, otherwise ``floor(lo)``.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    if np.all(np.abs(lo) <= ORIGIN_THRESHOLD) and np.all(np.abs(hi) <= ORIGIN_THRESHOLD):
        return np.zeros(3)
    return np.floor(lo)


def sampled_origin(x: np.ndarray, y: np.ndarray, z: np.ndarray, *, samples: int = 65536) -> np.ndarray:
    """:func:`choose_origin` from an evenly strided sample of (memory-mapped) coordinate columns.

    Streaming readers fix the origin before the first chunk; taking it from a sample of the whole
    file, not from the first chunk, makes it independent of the chunk size while touching at most
    ``samples`` points of the file.

    Parameters
    ----------
    x, y, z : (N,) arrays
        Coordinate columns (views into a memory map are fine).
    """
    step = max(1, len(x) // samples)
    pts = np.stack([np.asarray(c[::step], dtype=np.float64) for c in (x, y, z)], axis=1)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return np.zeros(3)
    return choose_origin(pts.min(axis=0), pts.max(axis=0))


@dataclass(eq=False)
class PointCloud:
    """Points with optional per-point attributes.

    Parameters
    ----------
    xyz : (N, 3) float32
        Coordinates relative to ``origin``.
    origin : (3,) float64
        Offset to add to ``xyz`` for the input's coordinates.
    intensity : (N,) float32, optional
        Return intensity, in the file's own units.
    rgb : (N, 3) uint8, optional
        Colour.
    fields : dict of str to (N,) or (N, k) arrays
        Any other per-point property of the file (``classification``, ``normal_x``, ...).
    dropped : int
        Points of the file that were dropped because a coordinate was not finite (or the scanner
        marked them invalid). Indices into the cloud count only the points kept.
    source : str, optional
        The file the cloud was read from.
    """

    xyz: np.ndarray
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    intensity: np.ndarray | None = None
    rgb: np.ndarray | None = None
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    dropped: int = 0
    source: str | None = None

    def __post_init__(self) -> None:
        self.xyz = np.ascontiguousarray(self.xyz, dtype=np.float32)
        if self.xyz.ndim != 2 or self.xyz.shape[1] != 3:
            raise ParameterError(f"xyz must have shape (N, 3), got {self.xyz.shape}")
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(3)
        n = len(self.xyz)
        if self.intensity is not None:
            self.intensity = np.asarray(self.intensity, dtype=np.float32).reshape(-1)
            _check_len("intensity", self.intensity, n)
        if self.rgb is not None:
            self.rgb = np.asarray(self.rgb, dtype=np.uint8)
            if self.rgb.shape != (n, 3):
                raise ParameterError(f"rgb must have shape ({n}, 3), got {self.rgb.shape}")
        for name, values in self.fields.items():
            _check_len(name, values, n)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_absolute(
        cls,
        points: np.ndarray,
        *,
        origin: np.ndarray | None = None,
        intensity: np.ndarray | None = None,
        rgb: np.ndarray | None = None,
        fields: dict[str, np.ndarray] | None = None,
        source: str | None = None,
        drop_nonfinite: bool = True,
        dropped: int = 0,
    ) -> "PointCloud":
        """Build a cloud from absolute (float64) coordinates, dropping non-finite points.

        Parameters
        ----------
        points : (N, 3) array_like
            Absolute coordinates.
        origin : (3,) array_like, optional
            Origin to use; by default :func:`choose_origin` of the finite points' bounds.
        intensity, rgb, fields :
            Per-point attributes, filtered together with the points.
        drop_nonfinite : bool
            Drop points with a NaN or infinite coordinate and count them in ``dropped``.
        dropped : int
            Points already dropped upstream (added to the count).
        """
        pts = np.asarray(points)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ParameterError(f"points must have shape (N, 3), got {pts.shape}")
        keep = None
        if drop_nonfinite:
            finite = np.isfinite(pts).all(axis=1)
            if not finite.all():
                keep = finite
        if keep is not None:
            pts = pts[keep]
            dropped += int(len(keep) - keep.sum())
            intensity = None if intensity is None else np.asarray(intensity)[keep]
            rgb = None if rgb is None else np.asarray(rgb)[keep]
            fields = {k: np.asarray(v)[keep] for k, v in (fields or {}).items()}
        if origin is None:
            if len(pts):
                origin = choose_origin(pts.min(axis=0), pts.max(axis=0))
            else:
                origin = np.zeros(3)
        origin = np.asarray(origin, dtype=np.float64)
        xyz = (pts.astype(np.float64, copy=False) - origin).astype(np.float32)
        return cls(xyz, origin, intensity, rgb, dict(fields or {}), dropped, source)

    @classmethod
    def concatenate(cls, parts: list["PointCloud"], *, source: str | None = None) -> "PointCloud":
        """Join clouds into one, re-expressed relative to the first part's origin.

        Attributes present in only some parts are dropped (they would be undefined for the rest).
        """
        if not parts:
            raise EmptyCloudError("no point cloud to concatenate")
        origin = parts[0].origin
        xyz = np.concatenate(
            [
                p.xyz if np.array_equal(p.origin, origin)
                else (p.xyz.astype(np.float64) + (p.origin - origin)).astype(np.float32)
                for p in parts
            ]
        )
        intensity = (
            np.concatenate([p.intensity for p in parts])
            if all(p.intensity is not None for p in parts) else None
        )
        rgb = np.concatenate([p.rgb for p in parts]) if all(p.rgb is not None for p in parts) else None
        common = set(parts[0].fields)
        for p in parts[1:]:
            common &= set(p.fields)
        fields = {k: np.concatenate([p.fields[k] for p in parts]) for k in sorted(common)}
        return cls(xyz, origin, intensity, rgb, fields, sum(p.dropped for p in parts),
                   source or parts[0].source)

    # ------------------------------------------------------------------ views
    def __len__(self) -> int:
        return len(self.xyz)

    @property
    def n_points(self) -> int:
        """Number of points kept."""
        return len(self.xyz)

    def absolute(self) -> np.ndarray:
        """(N, 3) float64 coordinates in the input's frame."""
        return self.xyz.astype(np.float64) + self.origin

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Absolute minimum and maximum corners, each (3,) float64."""
        if not len(self):
            raise EmptyCloudError(f"{self.source or 'cloud'}: no finite point")
        return (self.xyz.min(axis=0).astype(np.float64) + self.origin,
                self.xyz.max(axis=0).astype(np.float64) + self.origin)

    def field_names(self) -> list[str]:
        """Names of the attributes present, in a stable order."""
        names = ["x", "y", "z"]
        if self.intensity is not None:
            names.append("intensity")
        if self.rgb is not None:
            names += ["red", "green", "blue"]
        return names + list(self.fields)

    def subset(self, selection: np.ndarray) -> "PointCloud":
        """The points picked by a boolean mask or an index array, with their attributes."""
        return PointCloud(
            self.xyz[selection],
            self.origin.copy(),
            None if self.intensity is None else self.intensity[selection],
            None if self.rgb is None else self.rgb[selection],
            {k: v[selection] for k, v in self.fields.items()},
            0,
            self.source,
        )

    def describe(self) -> str:
        """Several lines for ``slicetrack info``."""
        if len(self):
            lo, hi = self.bounds()
            size = hi - lo
            box = (f"bounds    min ({lo[0]:.4f}, {lo[1]:.4f}, {lo[2]:.4f})\n"
                   f"          max ({hi[0]:.4f}, {hi[1]:.4f}, {hi[2]:.4f})\n"
                   f"          size {size[0]:.3f} x {size[1]:.3f} x {size[2]:.3f} m")
        else:
            box = "bounds    (empty)"
        extra = []
        for k, v in self.fields.items():
            shape = "" if v.ndim == 1 else f"[{v.shape[1]}]"
            extra.append(f"{k}{shape}:{v.dtype}")
        lines = [
            f"file      {self.source}" if self.source else None,
            f"points    {len(self):,}",
            f"dropped   {self.dropped:,} non-finite or invalid",
            box,
            f"origin    ({self.origin[0]:.3f}, {self.origin[1]:.3f}, {self.origin[2]:.3f})",
            "fields    " + ", ".join(
                ["x, y, z"]
                + (["intensity"] if self.intensity is not None else [])
                + (["rgb"] if self.rgb is not None else [])
                + extra
            ),
        ]
        return "\n".join(line for line in lines if line is not None)


def _check_len(name: str, values: np.ndarray, n: int) -> None:
    if len(values) != n:
        raise ParameterError(f"field {name!r} has {len(values)} values for {n} points")
