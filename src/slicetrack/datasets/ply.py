"""PLY: ascii and binary (either endianness), any vertex properties, float or double.

Binary files are memory-mapped and stream in chunks. The writer writes binary little-endian PLY with
xyz as float, or double when any absolute coordinate exceeds 1e5 (DESIGN.md section 3), plus
intensity, colour and any extra 1-D field with its own type (an int ``cylinder``, a uint8
``semantic``); :class:`PlyWriter` appends chunk by chunk for clouds that never sit in memory whole.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slicetrack.datasets.columns import cloud_from_columns
from slicetrack.datasets.pointcloud import PointCloud, sampled_origin
from slicetrack.datasets.reader import DEFAULT_CHUNK_POINTS, CloudReader
from slicetrack.errors import CloudFormatError

__all__ = ["PlyReader", "PlyWriter", "write_ply", "PLY_TYPES", "DOUBLE_THRESHOLD"]

#: PLY scalar type names (both spellings) to numpy type codes without byte order.
PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_NUMPY_TO_PLY = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
                 "f4": "float", "f8": "double"}

#: A written PLY stores xyz as double when any absolute coordinate exceeds this (metres).
DOUBLE_THRESHOLD = 1e5

#: points per chunk when a whole cloud is written (bounds the memory of writing to a few MB)
WRITE_CHUNK_POINTS = 1 << 18


@dataclass(frozen=True)
class _Element:
    name: str
    count: int
    properties: tuple[tuple[str, str], ...]  # (name, type code) for scalars
    lists: tuple[tuple[str, str, str], ...]  # (name, count type, item type)


class PlyReader(CloudReader):
    """Reader of ``.ply`` files; binary ones stream from a memory map."""

    format = "ply"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self._parse_header()
        self.streams = self._encoding != "ascii"

    # ------------------------------------------------------------------ header
    def _parse_header(self) -> None:
        with open(self.path, "rb") as f:
            head = f.read(1 << 16)
        if not head.startswith(b"ply"):
            raise self._fail("not a PLY file (no 'ply' magic)")
        end = head.find(b"end_header")
        if end < 0:
            raise self._fail("PLY header has no end_header (truncated or malformed)")
        nl = head.find(b"\n", end)
        if nl < 0:
            raise self._fail("PLY header ends without a newline (truncated)")
        self._data_offset = nl + 1
        lines = head[:end].decode("ascii", "replace").splitlines()
        encoding = None
        elements: list[_Element] = []
        current: dict | None = None

        def close() -> None:
            if current is not None:
                elements.append(_Element(current["name"], current["count"], tuple(current["props"]),
                                         tuple(current["lists"])))

        for lineno, raw in enumerate(lines[1:], start=2):
            words = raw.split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "format":
                if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                    raise self._fail(f"header line {lineno}: unknown PLY format {raw.strip()!r}")
                encoding = words[1]
            elif words[0] == "element":
                close()
                if len(words) != 3 or not words[2].isdigit():
                    raise self._fail(f"header line {lineno}: malformed element line {raw.strip()!r}")
                current = {"name": words[1], "count": int(words[2]), "props": [], "lists": []}
            elif words[0] == "property":
                if current is None:
                    raise self._fail(f"header line {lineno}: property before any element")
                if len(words) == 5 and words[1] == "list":
                    if words[2] not in PLY_TYPES or words[3] not in PLY_TYPES:
                        raise self._fail(f"header line {lineno}: unknown list type in {raw.strip()!r}")
                    current["lists"].append((words[4], PLY_TYPES[words[2]], PLY_TYPES[words[3]]))
                elif len(words) == 3 and words[1] in PLY_TYPES:
                    current["props"].append((words[2], PLY_TYPES[words[1]]))
                else:
                    raise self._fail(f"header line {lineno}: unknown property {raw.strip()!r}")
            else:
                raise self._fail(f"header line {lineno}: unexpected {raw.strip()!r}")
        close()
        if encoding is None:
            raise self._fail("PLY header has no format line")
        vertex = [e for e in elements if e.name == "vertex"]
        if not vertex:
            raise self._fail("PLY file has no vertex element")
        self._encoding = encoding
        self._elements = elements
        self._vertex = vertex[0]
        if self._vertex.lists:
            raise self._fail("vertex element with list properties is not supported")
        names = [p[0].lower() for p in self._vertex.properties]
        if not {"x", "y", "z"} <= set(names):
            raise self._fail(f"vertex element has no x, y, z among {names}")
        order = "<" if encoding == "binary_little_endian" else ">"
        self._dtype = np.dtype([(n, order + t) for n, t in self._vertex.properties])
        if encoding != "ascii":
            skip = 0
            for e in elements:
                if e is self._vertex:
                    break
                if e.lists:
                    raise self._fail(f"element {e.name!r} with list properties before the vertices "
                                     "is not supported in binary PLY")
                skip += e.count * np.dtype([(n, order + t) for n, t in e.properties]).itemsize
            self._vertex_offset = self._data_offset + skip
            need = self._vertex_offset + self._vertex.count * self._dtype.itemsize
            size = self.path.stat().st_size
            if size < need:
                have = max(0, (size - self._vertex_offset) // max(1, self._dtype.itemsize))
                raise self._fail(f"truncated: header announces {self._vertex.count:,} vertices, "
                                 f"the file holds {have:,}")

    @property
    def count(self) -> int:
        return self._vertex.count

    @property
    def properties(self) -> list[str]:
        """Vertex property names in file order."""
        return [p[0] for p in self._vertex.properties]

    # ------------------------------------------------------------------ data
    def records(self) -> np.ndarray:
        """The vertex records of a binary file as a read-only memory map, (count,) structured."""
        if self._encoding == "ascii":
            raise self._fail("records() needs a binary PLY")
        if self._vertex.count == 0:
            return np.zeros(0, dtype=self._dtype)
        return np.memmap(self.path, dtype=self._dtype, mode="r", offset=self._vertex_offset,
                         shape=(self._vertex.count,))

    def iter_record_chunks(self, chunk_points: int = DEFAULT_CHUNK_POINTS) -> Iterator[np.ndarray]:
        """The vertex records of a binary file in consecutive chunks, read (not mapped) from disk.

        Plain reads keep the resident memory at one chunk however large the file; a memory map
        would leave every page it touched resident.
        """
        if self._encoding == "ascii":
            raise self._fail("chunked record reading needs a binary PLY")
        with open(self.path, "rb") as f:
            f.seek(self._vertex_offset)
            for start in range(0, self._vertex.count, chunk_points):
                k = min(chunk_points, self._vertex.count - start)
                rec = np.fromfile(f, dtype=self._dtype, count=k)
                if len(rec) != k:
                    raise self._fail(f"truncated at vertex {start + len(rec):,} of {self._vertex.count:,}")
                yield rec

    def _strided_columns(self, names: list[str], *, samples: int = 65536,
                         chunk_points: int = 1 << 20) -> list[np.ndarray]:
        """Every ``count // samples``-th value of some properties (the sample
        :func:`~slicetrack.datasets.pointcloud.sampled_origin` takes), read a chunk at a time: a
        memory map of the file would leave every page the stride touched resident."""
        step = max(1, self._vertex.count // samples)
        out: list[list[np.ndarray]] = [[] for _ in names]
        start = 0
        for rec in self.iter_record_chunks(chunk_points):
            first = (-start) % step                 # the first multiple of step in this chunk
            for col, n in zip(out, names):
                col.append(np.asarray(rec[n][first::step]))
            start += len(rec)
        return [np.concatenate(c) if c else np.zeros(0) for c in out]

    def read_columns(self, names: list[str], chunk_points: int = DEFAULT_CHUNK_POINTS) -> dict[str, np.ndarray]:
        """Whole vertex properties by name (``["instance"]``), without the rest of the records.

        Raises
        ------
        CloudFormatError
            A property the file does not have.
        """
        missing = [n for n in names if n not in self._dtype.names]
        if missing:
            raise self._fail(f"no vertex properties {missing} (it has {list(self._dtype.names)})")
        out = {n: np.empty(self._vertex.count, dtype=self._dtype[n].newbyteorder("=")) for n in names}
        pos = 0
        for rec in self.iter_record_chunks(chunk_points):
            for n in names:
                out[n][pos:pos + len(rec)] = rec[n]
            pos += len(rec)
        return out

    def iter_chunks(self, chunk_points: int = DEFAULT_CHUNK_POINTS, *,
                    xyz_only: bool = False) -> Iterator[PointCloud]:
        if not self.streams:
            yield from super().iter_chunks(chunk_points, xyz_only=xyz_only)
            return
        names = [n for n in self._dtype.names if not xyz_only or n.lower() in ("x", "y", "z")]
        lower = {n.lower(): n for n in self._dtype.names}
        origin = sampled_origin(*self._strided_columns([lower[a] for a in "xyz"]))
        for part in self.iter_record_chunks(chunk_points):
            cols = {name: np.asarray(part[name]) for name in names}
            yield cloud_from_columns(cols, path=str(self.path), origin=origin)

    def _read_all(self) -> PointCloud:
        with open(self.path, "rb") as f:
            f.seek(self._data_offset)
            text = f.read().decode("ascii", "replace")
        lines = text.splitlines()
        start = 0
        for e in self._elements:
            if e is self._vertex:
                break
            start += e.count
        body = lines[start:start + self._vertex.count]
        if len(body) < self._vertex.count:
            raise self._fail(f"truncated: header announces {self._vertex.count:,} vertices, "
                             f"the file holds {len(body):,}")
        if self._vertex.count == 0:
            return cloud_from_columns({n: np.zeros(0) for n in self._dtype.names}, path=str(self.path))
        n_props = len(self._vertex.properties)
        try:
            table = np.loadtxt(io.StringIO("\n".join(body)), dtype=np.float64, ndmin=2)
        except ValueError as exc:
            raise self._fail(f"malformed ascii vertex data: {exc}") from None
        if table.shape[1] != n_props:
            raise self._fail(f"ascii vertices have {table.shape[1]} values per line, "
                             f"the header declares {n_props}")
        cols = {name: table[:, k].astype(np.dtype(t)) if t[0] in "iu" else table[:, k]
                for k, (name, t) in enumerate(self._vertex.properties)}
        return cloud_from_columns(cols, path=str(self.path))


# ---------------------------------------------------------------------- writing
class PlyWriter:
    """Binary little-endian PLY written chunk by chunk.

    The vertex count is patched into the header on :meth:`close`, so the total need not be known in
    advance. Use as a context manager; a writer that fails midway removes its partial file.

    Parameters
    ----------
    path : str or Path
        Output file.
    extra : dict of str to numpy dtype, optional
        Extra scalar properties every chunk supplies, in this order (``{"instance": np.int32}``).
    intensity, rgb : bool
        Whether chunks carry intensity and colour.
    double : bool
        Store xyz as double (needed when any absolute coordinate exceeds 1e5).
    """

    _COUNT_WIDTH = 12

    def __init__(self, path: str | Path, *, extra: dict[str, np.dtype] | None = None,
                 intensity: bool = False, rgb: bool = False, double: bool = False) -> None:
        self.path = Path(path)
        xyz_t = "<f8" if double else "<f4"
        fields = [("x", xyz_t), ("y", xyz_t), ("z", xyz_t)]
        if intensity:
            fields.append(("intensity", "<f4"))
        if rgb:
            fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        for name, dt in (extra or {}).items():
            dt = np.dtype(dt)
            if dt.kind == "b":
                dt = np.dtype("u1")
            code = dt.str.lstrip("<>|=")
            if code not in _NUMPY_TO_PLY:
                raise CloudFormatError(f"{self.path}: field {name!r} of type {dt} cannot be stored in PLY")
            fields.append((name, "<" + code if dt.itemsize > 1 else code))
        self.dtype = np.dtype(fields)
        self._extra = list((extra or {}).keys())
        self._intensity, self._rgb = intensity, rgb
        self.count = 0
        self._f = open(self.path, "wb")
        self._f.write(self._header(0))

    def _header(self, n: int) -> bytes:
        lines = ["ply", "format binary_little_endian 1.0", "comment written by slicetrack",
                 # padded to a fixed width so close() can patch the count in place
                 f"element vertex {n}" + " " * (self._COUNT_WIDTH - len(str(n)))]
        for name in self.dtype.names:
            code = self.dtype[name].str.lstrip("<>|=")
            lines.append(f"property {_NUMPY_TO_PLY[code]} {name}")
        lines.append("end_header")
        return ("\n".join(lines) + "\n").encode("ascii")

    def write(self, points: np.ndarray, *, intensity: np.ndarray | None = None,
              rgb: np.ndarray | None = None, **extra: np.ndarray) -> None:
        """Append points.

        Parameters
        ----------
        points : (n, 3) float64
            Absolute coordinates.
        intensity : (n,) array, optional
        rgb : (n, 3) uint8, optional
        **extra : (n,) arrays
            One per extra property named at construction.
        """
        points = np.asarray(points)
        rec = np.empty(len(points), dtype=self.dtype)
        rec["x"], rec["y"], rec["z"] = points[:, 0], points[:, 1], points[:, 2]
        if self._intensity:
            rec["intensity"] = intensity
        if self._rgb:
            rec["red"], rec["green"], rec["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
        missing = set(self._extra) - set(extra)
        if missing:
            raise CloudFormatError(f"{self.path}: chunk lacks the fields {sorted(missing)}")
        for name in self._extra:
            rec[name] = extra[name]
        self._f.write(rec.view(np.uint8))          # no bytes copy of the chunk
        self.count += len(points)

    def close(self) -> None:
        """Patch the vertex count into the header and close the file."""
        if self._f.closed:
            return
        self._f.seek(0)
        self._f.write(self._header(self.count))
        self._f.close()

    def abort(self) -> None:
        """Close and delete the partial file."""
        if not self._f.closed:
            self._f.close()
        self.path.unlink(missing_ok=True)

    def __enter__(self) -> "PlyWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_ply(path: str | Path, cloud: PointCloud, *, extra: dict[str, np.ndarray] | None = None) -> Path:
    """Write a cloud as binary little-endian PLY, with its 1-D fields and any ``extra`` ones.

    Parameters
    ----------
    path : str or Path
    cloud : PointCloud
    extra : dict of str to (N,) arrays, optional
        Further per-point properties (the per-point ``cylinder`` labels of a detection, say).

    Returns
    -------
    Path
        The file written. It is written beside its final name and renamed, so a failure leaves
        no partial file.
    """
    path = Path(path)
    fields = {k: v for k, v in cloud.fields.items() if v.ndim == 1}
    for k, v in cloud.fields.items():
        if v.ndim == 2:
            for j in range(v.shape[1]):
                fields[f"{k}_{j}"] = v[:, j]
    fields.update(extra or {})
    n = len(cloud)
    # a chunk at a time: the whole cloud's float64 coordinates and records would be 4x its xyz
    lo, hi = (cloud.bounds() if n else (np.zeros(3), np.zeros(3)))
    double = bool(n) and float(max(np.abs(lo).max(), np.abs(hi).max())) > DOUBLE_THRESHOLD
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with PlyWriter(tmp, extra={k: np.asarray(v).dtype for k, v in fields.items()},
                   intensity=cloud.intensity is not None, rgb=cloud.rgb is not None,
                   double=double) as w:
        for a in range(0, max(n, 1), WRITE_CHUNK_POINTS):
            b = min(n, a + WRITE_CHUNK_POINTS)
            w.write(cloud.xyz[a:b].astype(np.float64) + cloud.origin,
                    intensity=None if cloud.intensity is None else cloud.intensity[a:b],
                    rgb=None if cloud.rgb is None else cloud.rgb[a:b],
                    **{k: np.asarray(v)[a:b] for k, v in fields.items()})
    os.replace(tmp, path)
    return path
