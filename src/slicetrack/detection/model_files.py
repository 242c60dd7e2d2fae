"""Model directories (DESIGN.md section 3): ``model.json`` and ``arrays.npz``, never a pickle.

A part (``MODEL/detector/``, ``MODEL/tracker/``) holds ``model.json`` with its kind, format
version, parameters and training provenance, and ``arrays.npz`` with its learned arrays, read with
``allow_pickle=False`` so a model from a stranger cannot run code. A full model is a directory of
parts with a ``MODEL/model.json`` naming them.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from slicetrack.errors import ModelError

__all__ = ["write_part", "read_part", "write_index", "read_index"]


def write_part(path: str | Path, *, kind: str, version: int, params: dict, arrays: dict[str, np.ndarray],
               provenance: dict | None = None) -> Path:
    """Write one model part atomically (files written beside, then renamed)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    doc = {"kind": kind, "format_version": version, "params": params, "provenance": provenance or {}}
    tmp_json = path / f".model.json.{os.getpid()}.tmp"
    tmp_npz = path / f".arrays.{os.getpid()}.tmp.npz"
    tmp_json.write_text(json.dumps(doc, indent=1, default=_json_default), encoding="utf-8")
    np.savez_compressed(tmp_npz, **{k: np.asarray(v) for k, v in arrays.items()})
    os.replace(tmp_npz, path / "arrays.npz")
    os.replace(tmp_json, path / "model.json")
    return path


def read_part(path: str | Path, *, kind: str, version: int) -> tuple[dict, dict[str, np.ndarray]]:
    """``(model.json document, arrays)`` of a part, checked.

    Raises
    ------
    ModelError
        Missing or corrupt files, another kind, another format version.
    """
    path = Path(path)
    doc_path, npz = path / "model.json", path / "arrays.npz"
    if not doc_path.exists():
        raise ModelError(f"{doc_path}: no such file (not a {kind} model)")
    try:
        doc = json.loads(doc_path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ModelError(f"{doc_path}: corrupt ({exc})") from None
    if doc.get("kind") != kind:
        raise ModelError(f"{doc_path}: a {doc.get('kind')!r} model, expected {kind!r}")
    if doc.get("format_version") != version:
        raise ModelError(f"{doc_path}: format version {doc.get('format_version')}, this slicetrack reads {version}")
    if not npz.exists():
        raise ModelError(f"{npz}: no such file")
    try:
        with np.load(npz, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise ModelError(f"{npz}: corrupt ({exc})") from None
    return doc, arrays


def write_index(path: str | Path, parts: dict[str, str], *, provenance: dict | None = None) -> Path:
    """``MODEL/model.json`` naming the parts (``{"detector": "detector"}``)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    (path / "model.json").write_text(json.dumps({"kind": "slicetrack-model", "format_version": 1, "parts": parts,
                                                 "provenance": provenance or {}}, indent=1), encoding="utf-8")
    return path


def read_index(path: str | Path) -> dict:
    path = Path(path)
    doc_path = path / "model.json"
    try:
        doc = json.loads(doc_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelError(f"{doc_path}: no such file (not a model directory)") from None
    except json.JSONDecodeError as exc:
        raise ModelError(f"{doc_path}: corrupt ({exc})") from None
    if doc.get("kind") != "slicetrack-model":
        raise ModelError(f"{doc_path}: not a slicetrack model index")
    return doc


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")
