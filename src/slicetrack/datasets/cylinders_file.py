"""``cylinders.json`` and ``cylinders.csv`` (DESIGN.md section 3), and truth cylinders of a scene.

``cylinders.json`` is ``{"cylinders": [{"id", "p0", "p1", "radius", "orientation", "n_points",
"score"}, ...], ...}``: ``p0``/``p1`` the axis end points (metres, the input's coordinates). Other
top-level keys (``source``, ``units``, ...) and other keys of a row are allowed and kept by a round
trip. ``cylinders.csv`` holds the same rows, one a line, under the header
``id,p0_x,p0_y,p0_z,p1_x,p1_y,p1_z,radius,orientation,n_points,score`` (extra row keys live only in
the JSON file). Numbers are written as the shortest text that reads back exactly.

This module works on plain dicts, one per cylinder, with the keys above (``p0``, ``p1`` as lists of
three floats), so that the datasets layer does not import the geometry layer:
``slicetrack.geometry.cylinders.Cylinder.from_json`` turns a row into a ``Cylinder`` and
``Cylinder.to_json`` back.

A row is valid when ``id`` is an integer (unique in the file), ``p0`` and ``p1`` are three finite
numbers each and differ, ``radius`` is a positive finite number, ``orientation`` is ``invariant``,
``variant`` or empty, ``n_points`` is an integer >= 0 and ``score`` a finite number. In
``cylinders.json`` the last three are optional (defaults "", 0 and 1.0). Any other content raises
:class:`CylinderFileError` with the file, the row and what is wrong in one line.
"""

from __future__ import annotations

import csv
import io
import json
import math
import numbers
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from slicetrack.datasets.mot import format_value
from slicetrack.datasets.sidecars import write_text_atomic
from slicetrack.errors import SlicetrackError

__all__ = ["CylinderFileError", "CSV_HEADER", "ORIENTATIONS", "read_cylinders_json", "write_cylinders_json",
           "read_cylinders_csv", "write_cylinders_csv", "read_cylinders", "read_truth_cylinders"]

#: The header of ``cylinders.csv``.
CSV_HEADER = ("id", "p0_x", "p0_y", "p0_z", "p1_x", "p1_y", "p1_z", "radius", "orientation", "n_points", "score")
#: Accepted orientation labels ("" = unknown).
ORIENTATIONS = ("invariant", "variant", "")

class CylinderFileError(SlicetrackError):
    """A ``cylinders.json``, ``cylinders.csv`` or ``scene.json`` is missing or malformed."""


# ---------------------------------------------------------------------- validation
def _where(path: Path, index: int, row: Mapping[str, Any]) -> str:
    ident = row.get("id") if isinstance(row, Mapping) else None
    return f"{path}: cylinder {ident!r} (entry {index})" if ident is not None else f"{path}: entry {index}"


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _is_int(value: Any) -> bool:
    return _is_number(value) and value == int(value)


def _clean_row(where: str, row: Any, *, min_id: int | None = None) -> dict[str, Any]:
    """A validated copy of one row with ``id``/``n_points`` as int, points as lists of floats;
    ``where`` starts every error message ("path: cylinder 3 (entry 2)")."""
    if not isinstance(row, Mapping):
        raise CylinderFileError(f"{where} is a {type(row).__name__}, expected an object")
    missing = [k for k in ("id", "p0", "p1", "radius") if k not in row]
    if missing:
        raise CylinderFileError(f"{where}: missing {', '.join(missing)}")
    out = dict(row)
    if not _is_int(row["id"]):
        raise CylinderFileError(f"{where}: id {row['id']!r} is not an integer")
    out["id"] = int(row["id"])
    if min_id is not None and out["id"] < min_id:
        raise CylinderFileError(f"{where}: id {out['id']} must be >= {min_id}")
    for key in ("p0", "p1"):
        p = row[key]
        if not (isinstance(p, Sequence) and not isinstance(p, str) and len(p) == 3 and all(map(_is_number, p))):
            raise CylinderFileError(f"{where}: {key} {p!r} is not three finite numbers")
        out[key] = [float(v) for v in p]
    if out["p0"] == out["p1"]:
        raise CylinderFileError(f"{where}: p0 and p1 are the same point {out['p0']}, the axis has no direction")
    if not (_is_number(row["radius"]) and row["radius"] > 0):
        raise CylinderFileError(f"{where}: radius {row['radius']!r} is not a positive number")
    out["radius"] = float(row["radius"])
    orientation = row.get("orientation", "")
    if orientation is None:
        orientation = ""
    if orientation not in ORIENTATIONS:
        raise CylinderFileError(f"{where}: orientation {orientation!r}, expected invariant, variant or empty")
    out["orientation"] = orientation
    n_points = row.get("n_points", 0)
    if not (_is_int(n_points) and n_points >= 0):
        raise CylinderFileError(f"{where}: n_points {n_points!r} is not an integer >= 0")
    out["n_points"] = int(n_points)
    score = row.get("score", 1.0)
    if not _is_number(score):
        raise CylinderFileError(f"{where}: score {score!r} is not a finite number")
    out["score"] = float(score)
    return out


def _clean_rows(path: Path, rows: Any, *, min_id: int | None = None) -> list[dict[str, Any]]:
    if not isinstance(rows, list):
        raise CylinderFileError(f"{path}: \"cylinders\" is a {type(rows).__name__}, expected a list")
    out, seen = [], set()
    for i, row in enumerate(rows):
        clean = _clean_row(_where(path, i, row), row, min_id=min_id)
        if clean["id"] in seen:
            raise CylinderFileError(f"{_where(path, i, row)}: id {clean['id']} appears twice")
        seen.add(clean["id"])
        out.append(clean)
    return out


def _row_of(item: Any) -> Any:
    """Accept plain dicts and objects with a ``to_json()`` (a ``Cylinder``)."""
    to_json = getattr(item, "to_json", None)
    return to_json() if callable(to_json) else item


def _load_json(path: Path) -> Any:
    if not path.is_file():
        raise CylinderFileError(f"{path}: no such file")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise CylinderFileError(f"{path}: not a UTF-8 text file") from None
    except json.JSONDecodeError as exc:
        raise CylinderFileError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except OSError as exc:
        raise CylinderFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None


# ---------------------------------------------------------------------- cylinders.json
def read_cylinders_json(path: str | Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Read and validate a ``cylinders.json``.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    rows : list of dict
        One per cylinder, in file order, with every key of the contract (defaults filled in) and
        any other key of the row as it was.
    meta : dict
        The other top-level keys of the document (``source``, ``units``, ...).

    Raises
    ------
    CylinderFileError
        Missing file, not JSON, no ``cylinders`` list, or an invalid row.
    """
    path = Path(path)
    doc = _load_json(path)
    if not isinstance(doc, dict):
        raise CylinderFileError(f"{path}: the document is a {type(doc).__name__}, expected an object "
                                "with a \"cylinders\" list")
    if "cylinders" not in doc:
        raise CylinderFileError(f"{path}: no \"cylinders\" key (keys: {', '.join(map(str, doc)) or 'none'})")
    rows = _clean_rows(path, doc["cylinders"])
    return rows, {k: v for k, v in doc.items() if k != "cylinders"}


def write_cylinders_json(path: str | Path, cylinders: Sequence[Any], *, meta: Mapping[str, Any] | None = None
                         ) -> Path:
    """Write a ``cylinders.json`` atomically.

    Parameters
    ----------
    path : str or Path
    cylinders : sequence of dict or of objects with ``to_json()``
        The rows (validated as when read; defaults filled in).
    meta : mapping, optional
        Other top-level keys (``source``, ``units``, ...); must not hold ``cylinders``.

    Raises
    ------
    CylinderFileError
        An invalid row or a ``cylinders`` key in ``meta``.
    """
    path = Path(path)
    meta = dict(meta or {})
    if "cylinders" in meta:
        raise CylinderFileError(f"{path}: meta must not hold a \"cylinders\" key")
    rows = _clean_rows(path, [_row_of(c) for c in cylinders])
    doc = {"cylinders": rows, **meta}
    try:
        text = json.dumps(doc, indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise CylinderFileError(f"{path}: cannot be written as JSON ({exc})") from None
    return write_text_atomic(path, text + "\n")


# ---------------------------------------------------------------------- cylinders.csv
def _csv_value(path: Path, lineno: int, name: str, text: str, kind: type) -> Any:
    try:
        value = float(text)
    except ValueError:
        raise CylinderFileError(f"{path}:{lineno}: {name} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise CylinderFileError(f"{path}:{lineno}: {name} {text!r} is not finite")
    if kind is int:
        if value != int(value):
            raise CylinderFileError(f"{path}:{lineno}: {name} {text!r} is not an integer")
        return int(value)
    return value


def read_cylinders_csv(path: str | Path) -> list[dict[str, Any]]:
    """Read and validate a ``cylinders.csv`` (header :data:`CSV_HEADER`).

    Returns
    -------
    list of dict
        The rows in the form :func:`read_cylinders_json` returns.

    Raises
    ------
    CylinderFileError
        Missing file, wrong header, wrong field count, or an invalid value (with the line number).
    """
    path = Path(path)
    if not path.is_file():
        raise CylinderFileError(f"{path}: no such file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise CylinderFileError(f"{path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise CylinderFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    reader = csv.reader(io.StringIO(text))
    try:
        first = next(reader)
    except StopIteration:
        raise CylinderFileError(f"{path}: empty file, expected the header {','.join(CSV_HEADER)}") from None
    if tuple(h.strip() for h in first) != CSV_HEADER:
        raise CylinderFileError(f"{path}:1: header {','.join(first)!r}, expected {','.join(CSV_HEADER)!r}")
    rows, lines = [], []
    for lineno, fields in enumerate(reader, start=2):
        if not fields or all(not f.strip() for f in fields):
            continue
        if len(fields) != len(CSV_HEADER):
            raise CylinderFileError(f"{path}:{lineno}: {len(fields)} fields, expected {len(CSV_HEADER)}")
        f = [x.strip() for x in fields]
        num = [_csv_value(path, lineno, CSV_HEADER[k], f[k], int if k in (0, 9) else float)
               for k in (0, 1, 2, 3, 4, 5, 6, 7, 9, 10)]
        rows.append({"id": num[0], "p0": num[1:4], "p1": num[4:7], "radius": num[7], "orientation": f[8],
                     "n_points": num[8], "score": num[9]})
        lines.append(lineno)
    out, seen = [], set()
    for row, lineno in zip(rows, lines):
        clean = _clean_row(f"{path}:{lineno}: cylinder {row['id']}", row)
        if clean["id"] in seen:
            raise CylinderFileError(f"{path}:{lineno}: cylinder id {clean['id']} appears twice")
        seen.add(clean["id"])
        out.append(clean)
    return out


def write_cylinders_csv(path: str | Path, cylinders: Sequence[Any]) -> Path:
    """Write a ``cylinders.csv`` atomically, rows in the given order (extra row keys are dropped).

    Parameters
    ----------
    path : str or Path
    cylinders : sequence of dict or of objects with ``to_json()``

    Raises
    ------
    CylinderFileError
        An invalid row.
    """
    path = Path(path)
    rows = _clean_rows(path, [_row_of(c) for c in cylinders])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_HEADER)
    for r in rows:
        w.writerow([r["id"], *map(format_value, r["p0"]), *map(format_value, r["p1"]), format_value(r["radius"]),
                    r["orientation"], r["n_points"], format_value(r["score"])])
    return write_text_atomic(path, buf.getvalue())


# ---------------------------------------------------------------------- any of them
def _resolve(path: Path, names: tuple[str, ...]) -> Path:
    if path.is_dir():
        for name in names:
            if (path / name).is_file():
                return path / name
        raise CylinderFileError(f"{path}: a folder without {' or '.join(names)}")
    if not path.exists():
        raise CylinderFileError(f"{path}: no such file")
    return path


def read_cylinders(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``cylinders.json`` or ``cylinders.csv`` (by suffix), or of the
    ``cylinders.json`` (else ``cylinders.csv``) in a folder such as a detection output ``OUT/``."""
    path = _resolve(Path(path), ("cylinders.json", "cylinders.csv"))
    if path.suffix.lower() == ".csv":
        return read_cylinders_csv(path)
    return read_cylinders_json(path)[0]


def read_truth_cylinders(path: str | Path) -> list[dict[str, Any]]:
    """Truth cylinders from a synthetic scene's ``scene.json`` or from a ``cylinders.json``/``.csv``.

    A ``scene.json`` (recognised by its ``distractors`` key, or by rows without ``orientation``
    carrying a ``kind``) lists ``id, kind, p0, p1, radius, ...`` per cylinder; its rows get
    ``orientation`` "" (a scene does not store it: it depends on the slicing axis), ``n_points`` 0
    and ``score`` 1.0 and keep their other keys (``kind``, ``length``, ...). A folder is searched
    for ``scene.json``, then ``cylinders.json``, then ``cylinders.csv``.

    Returns
    -------
    list of dict
        Rows as :func:`read_cylinders_json` returns them.

    Raises
    ------
    CylinderFileError
        Missing file or wrong schema, with the file and what is wrong.
    """
    path = _resolve(Path(path), ("scene.json", "cylinders.json", "cylinders.csv"))
    if path.suffix.lower() == ".csv":
        return read_cylinders_csv(path)
    doc = _load_json(path)
    if not isinstance(doc, dict) or "cylinders" not in doc:
        raise CylinderFileError(f"{path}: neither a scene.json nor a cylinders.json (expected an object with "
                                "a \"cylinders\" list)")
    rows = doc["cylinders"]
    is_scene = "distractors" in doc or (isinstance(rows, list) and any(
        isinstance(r, Mapping) and "kind" in r and "orientation" not in r for r in rows))
    if not is_scene:
        return read_cylinders_json(path)[0]
    return _clean_rows(path, rows, min_id=1)          # a scene's ids are point instances, > 0
