"""Shared fixtures: the shared data folder and small writers of files in formats we only read."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _shared() -> Path:
    for cand in (REPO.parent / "shared", REPO / "shared"):
        if (cand / "data").is_dir():
            return cand
    raise FileNotFoundError("the shared/ folder beside the checkout (with data/ and tools/) is missing")


@pytest.fixture(scope="session")
def shared() -> Path:
    """``../shared``: real scans, MOT files written by others, the contract checker."""
    return _shared()


@pytest.fixture(scope="session")
def real(shared: Path) -> Path:
    return shared / "data" / "real"


@pytest.fixture(scope="session")
def demo_output(tmp_path_factory) -> Path:
    """``slicetrack demo``'s folder: its cloud, seq-z, the detection output and ``truth.json`` (10 s).
    Tests that write into it take a copy."""
    from slicetrack.cli import main

    d = tmp_path_factory.mktemp("demo") / "demo"
    assert main(["demo", "-q", "-o", str(d)]) == 0
    return d


@pytest.fixture()
def out(demo_output, tmp_path) -> Path:
    """A private copy of :func:`demo_output` (review tests write ``review/`` and ``gt/`` into it)."""
    import shutil

    return shutil.copytree(demo_output, tmp_path / "out")


# ---------------------------------------------------------------------- PCD writer for tests
def lzf_literal(data: bytes) -> bytes:
    """A valid LZF stream of literal runs only (what a minimal compressor may emit)."""
    out = bytearray()
    for i in range(0, len(data), 32):
        block = data[i:i + 32]
        out.append(len(block) - 1)
        out += block
    return bytes(out)


def write_pcd(path: Path, columns: dict[str, np.ndarray], *, data: str, width: int | None = None,
              height: int = 1) -> Path:
    """Write a PCD 0.7 file with float32/uint32 fields in ascii, binary or binary_compressed."""
    names = list(columns)
    n = len(next(iter(columns.values())))
    types = ["U" if columns[k].dtype.kind == "u" else "F" for k in names]
    width = width or n // height
    header = (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {' '.join(names)}\n"
              f"SIZE {' '.join('4' for _ in names)}\nTYPE {' '.join(types)}\nCOUNT {' '.join('1' for _ in names)}\n"
              f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n")
    cols = [np.asarray(columns[k], dtype="<u4" if t == "U" else "<f4") for k, t in zip(names, types)]
    if data == "ascii":
        body = "\n".join(" ".join(repr(float(c[i])) if c.dtype.kind == "f" else str(int(c[i])) for c in cols)
                         for i in range(n)).encode() + b"\n"
    elif data == "binary":
        rec = np.empty(n, dtype=[(f"f{j}", c.dtype) for j, c in enumerate(cols)])
        for j, c in enumerate(cols):
            rec[f"f{j}"] = c
        body = rec.tobytes()
    else:
        raw = b"".join(c.tobytes() for c in cols)
        comp = lzf_literal(raw)
        body = struct.pack("<II", len(comp), len(raw)) + comp
    path.write_bytes(header.encode() + body)
    return path


@pytest.fixture()
def recorded_detector_training(monkeypatch) -> list[dict]:
    """``train_detector`` replaced by a stand-in that records the keyword arguments it is handed
    and ends the job at once (with a ParameterError saying "recorded")."""
    import slicetrack.trainer.detector as trainer
    from slicetrack.errors import ParameterError

    calls: list[dict] = []

    def stand_in(out, **kw):
        calls.append(kw)
        raise ParameterError("recorded")

    monkeypatch.setattr(trainer, "train_detector", stand_in)
    return calls
