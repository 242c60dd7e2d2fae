"""PCD (Point Cloud Library): ``DATA ascii``, ``binary`` and ``binary_compressed`` (LZF).

Organised clouds (``HEIGHT > 1``) keep their NaN placeholders in the file; like every non-finite
point they are dropped and counted. Packed ``rgb``/``rgba`` floats are unpacked to colour; fields
with ``COUNT > 1`` (descriptors) become (N, k) extra fields; padding fields named ``_`` are skipped.
"""

from __future__ import annotations

import io
from pathlib import Path

import numba
import numpy as np

from slicetrack.datasets.columns import cloud_from_columns
from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.datasets.reader import CloudReader

__all__ = ["PcdReader", "lzf_decompress"]

_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
          ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


@numba.njit(cache=True, nogil=True)
def _lzf_decode(src: np.ndarray, dst: np.ndarray) -> int:  # pragma: no cover - compiled
    ip, op = 0, 0
    n_in, n_out = src.size, dst.size
    while ip < n_in:
        ctrl = np.int64(src[ip])
        ip += 1
        if ctrl < 32:
            ctrl += 1
            if op + ctrl > n_out or ip + ctrl > n_in:
                return -1
            for k in range(ctrl):
                dst[op + k] = src[ip + k]
            ip += ctrl
            op += ctrl
        else:
            length = ctrl >> 5
            ref = op - ((ctrl & 0x1F) << 8) - 1
            if length == 7:
                if ip >= n_in:
                    return -1
                length += np.int64(src[ip])
                ip += 1
            if ip >= n_in:
                return -1
            ref -= np.int64(src[ip])
            ip += 1
            length += 2
            if op + length > n_out or ref < 0:
                return -1
            for k in range(length):  # byte by byte: source and target may overlap
                dst[op + k] = dst[ref + k]
            op += length
    return op


def lzf_decompress(data: bytes | np.ndarray, size: int) -> np.ndarray:
    """Decode an LZF stream (liblzf, as PCL writes it).

    Parameters
    ----------
    data : bytes or (n,) uint8
        The compressed bytes.
    size : int
        The uncompressed size the stream must produce.

    Returns
    -------
    (size,) uint8

    Raises
    ------
    ValueError
        When the stream is corrupt or does not decode to exactly ``size`` bytes.
    """
    src = np.frombuffer(data, dtype=np.uint8) if isinstance(data, (bytes, bytearray, memoryview)) else data
    dst = np.empty(size, dtype=np.uint8)
    got = _lzf_decode(src, dst)
    if got != size:
        raise ValueError(f"corrupt LZF stream (decoded {got} of {size} bytes)")
    return dst


class PcdReader(CloudReader):
    """Reader of ``.pcd`` files (PCD 0.5 to 0.7)."""

    format = "pcd"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self._parse_header()

    def _parse_header(self) -> None:
        with open(self.path, "rb") as f:
            raw = f.read(1 << 16)
        header: dict[str, list[str]] = {}
        pos = 0
        while True:
            nl = raw.find(b"\n", pos)
            if nl < 0:
                raise self._fail("PCD header has no DATA line (truncated or not a PCD file)")
            line = raw[pos:nl].decode("ascii", "replace").strip()
            pos = nl + 1
            if not line or line.startswith("#"):
                continue
            words = line.split()
            key = words[0].upper()
            if key not in ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
                           "POINTS", "DATA"):
                raise self._fail(f"not a PCD file (unexpected header line {line[:40]!r})")
            header[key] = words[1:]
            if key == "DATA":
                break
        self._data_offset = pos
        for key in ("FIELDS", "SIZE", "TYPE", "DATA"):
            if key not in header:
                raise self._fail(f"PCD header lacks {key}")
        fields = header["FIELDS"]
        n_f = len(fields)
        counts = header.get("COUNT", ["1"] * n_f)
        if not (len(header["SIZE"]) == len(header["TYPE"]) == len(counts) == n_f):
            raise self._fail("PCD header FIELDS, SIZE, TYPE and COUNT differ in length")
        try:
            sizes = [int(s) for s in header["SIZE"]]
            counts_i = [int(c) for c in counts]
            width = int(header.get("WIDTH", ["0"])[0])
            height = int(header.get("HEIGHT", ["1"])[0])
            points = int(header["POINTS"][0]) if "POINTS" in header else width * height
        except (ValueError, IndexError):
            raise self._fail("PCD header has a non-integer SIZE, COUNT, WIDTH, HEIGHT or POINTS") from None
        types = []
        for name, t, s in zip(fields, header["TYPE"], sizes):
            code = _TYPES.get((t.upper(), s))
            if code is None:
                raise self._fail(f"field {name!r} has an unsupported TYPE {t} SIZE {s}")
            types.append(code)
        self._fields = [(n, "<" + t if t[1] != "1" else t, c) for n, t, c in zip(fields, types, counts_i)]
        self._points = points
        self.width, self.height = width, height
        self._data = header["DATA"][0].lower() if header["DATA"] else ""
        if self._data not in ("ascii", "binary", "binary_compressed"):
            raise self._fail(f"unknown PCD DATA kind {' '.join(header['DATA'])!r}")
        if not {"x", "y", "z"} <= {n.lower() for n in fields}:
            raise self._fail(f"no x, y, z among the PCD fields {fields}")

    @property
    def count(self) -> int:
        return self._points

    def _read_all(self) -> PointCloud:
        n = self._points
        with open(self.path, "rb") as f:
            f.seek(self._data_offset)
            body = f.read()
        if self._data == "ascii":
            cols = self._ascii(body, n)
        elif self._data == "binary":
            dtype = self._record_dtype()
            if len(body) < n * dtype.itemsize:
                raise self._fail(f"truncated: header announces {n:,} points, "
                                 f"the data holds {len(body) // max(1, dtype.itemsize):,}")
            rec = np.frombuffer(body, dtype=dtype, count=n)
            cols = {name: rec[name] for name in dtype.names}
        else:
            cols = self._compressed(body, n)
        return cloud_from_columns(self._named(cols), path=str(self.path))

    def _record_dtype(self) -> np.dtype:
        parts = []
        for k, (name, t, c) in enumerate(self._fields):
            parts.append((f"{name}#{k}", t, (c,)) if c > 1 else (f"{name}#{k}", t))
        return np.dtype(parts)

    def _ascii(self, body: bytes, n: int) -> dict[str, np.ndarray]:
        width = sum(c for _, _, c in self._fields)
        lines = body.decode("ascii", "replace").splitlines()
        lines = [ln for ln in lines if ln.strip()]
        if len(lines) < n:
            raise self._fail(f"truncated: header announces {n:,} points, the file holds {len(lines):,}")
        try:
            table = np.loadtxt(io.StringIO("\n".join(lines[:n])), dtype=np.float64, ndmin=2)
        except ValueError as exc:
            raise self._fail(f"malformed ascii point data: {exc}") from None
        if n and table.shape[1] != width:
            raise self._fail(f"ascii points have {table.shape[1]} values per line, the header declares {width}")
        cols, j = {}, 0
        for k, (name, t, c) in enumerate(self._fields):
            block = table[:, j:j + c] if n else np.zeros((0, c))
            j += c
            if t.endswith(("u4", "i4")) and name.lower() in ("rgb", "rgba"):
                block = block.astype(np.uint32)
            elif name.lower() in ("rgb", "rgba"):
                block = block.astype(np.float32)
            elif t[-2] in "iu":
                block = block.astype(np.dtype(t))
            cols[f"{name}#{k}"] = block[:, 0] if c == 1 else block
        return cols

    def _compressed(self, body: bytes, n: int) -> dict[str, np.ndarray]:
        if len(body) < 8:
            raise self._fail("truncated: binary_compressed data has no size header")
        comp, uncomp = np.frombuffer(body[:8], dtype="<u4")
        if len(body) < 8 + int(comp):
            raise self._fail(f"truncated: compressed block of {int(comp):,} bytes, the file holds {len(body) - 8:,}")
        point_size = sum(np.dtype(t).itemsize * c for _, t, c in self._fields)
        if int(uncomp) != n * point_size:
            raise self._fail(f"binary_compressed block decodes to {int(uncomp):,} bytes, "
                             f"{n:,} points need {n * point_size:,}")
        try:
            raw = lzf_decompress(np.frombuffer(body, dtype=np.uint8, count=int(comp), offset=8), int(uncomp))
        except ValueError as exc:
            raise self._fail(str(exc)) from None
        cols, off = {}, 0
        for k, (name, t, c) in enumerate(self._fields):  # column-major: each field for all points
            nbytes = n * c * np.dtype(t).itemsize
            block = np.frombuffer(raw, dtype=t, count=n * c, offset=off)
            off += nbytes
            cols[f"{name}#{k}"] = block if c == 1 else block.reshape(n, c)
        return cols

    def _named(self, cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for key, values in cols.items():
            name = key.rsplit("#", 1)[0]
            if name == "_":
                continue
            if name.lower() in ("rgb", "rgba") and values.ndim == 1:
                packed = np.ascontiguousarray(values)
                packed = packed.view(np.uint32) if packed.dtype.itemsize == 4 else packed.astype(np.uint32)
                out["red"] = ((packed >> 16) & 0xFF).astype(np.uint8)
                out["green"] = ((packed >> 8) & 0xFF).astype(np.uint8)
                out["blue"] = (packed & 0xFF).astype(np.uint8)
                if name.lower() == "rgba":
                    out["alpha"] = ((packed >> 24) & 0xFF).astype(np.uint8)
                continue
            out[name] = values
        return out
