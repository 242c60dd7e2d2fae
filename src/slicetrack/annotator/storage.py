"""Loading and saving an annotation document in a sequence folder's ``gt/``, and autosave.

``gt/gt.txt`` gets every box (keyframes and interpolated), ``gt/keyframes.csv`` the keyframes,
``gt/tracks.csv`` the labels (DESIGN.md section 3). Reading inverts it: rows listed in
``keyframes.csv`` are keyframes; a row that the interpolation would not reproduce exactly is
promoted to a keyframe so nothing is lost; a missing frame inside a track is an outside keyframe.
A ground truth written by another tool (no ``keyframes.csv``) loads with every row a keyframe.

Autosave writes the whole document as JSON to ``SEQ/gt/.autosave.json`` through a temporary file
and a rename, so a crash at any moment leaves either the previous autosave or the new one.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from slicetrack.annotator.model import Box, Document, Keyframe, Track
from slicetrack.datasets import sidecars
from slicetrack.datasets.mot import MotTable
from slicetrack.datasets.sequence import SequenceFolder

__all__ = ["document_from_gt", "document_to_gt", "load_document", "save_document", "autosave",
           "read_autosave", "autosave_path", "AUTOSAVE_NAME", "document_to_json", "document_from_json"]

AUTOSAVE_NAME = ".autosave.json"


def document_from_gt(gt: MotTable, tracks: list[sidecars.TrackInfo], keyframes: np.ndarray | None, *,
                     frames: int, width: int, height: int) -> Document:
    """Build a document from gt rows, track labels and (optionally) the keyframe list."""
    doc = Document(frames, width, height)
    labels = {t.id: t for t in tracks}
    keys = None if keyframes is None else {(int(f), int(i)) for f, i in keyframes}
    flag = gt.column("flag") if gt.layout == 9 else np.ones(len(gt))
    vis = gt.column("visibility") if gt.layout == 9 else np.ones(len(gt))
    rows: dict[int, dict[int, tuple[Box, int, float]]] = {}
    all_frames, all_ids, all_boxes = gt.frame.tolist(), gt.ids.tolist(), gt.boxes.tolist()
    flag, vis = flag.tolist(), vis.tolist()
    for f, tid, b, fl, vi in zip(all_frames, all_ids, all_boxes, flag, vis):
        rows.setdefault(tid, {})[f] = (Box(*b), int(fl), float(vi))
    for tid in sorted(set(rows) | set(labels)):
        info = labels.get(tid, sidecars.TrackInfo(tid))
        track = Track(tid, info.orientation, info.cylinder_id, info.note)
        mine = rows.get(tid, {})
        frames_sorted = sorted(mine)
        for j, f in enumerate(frames_sorted):
            box, fl, vi = mine[f]
            if keys is None or (f, tid) in keys or j == 0 or j == len(frames_sorted) - 1:
                track.keyframes[f] = Keyframe(box, False, fl, vi)
            if j + 1 < len(frames_sorted) and frames_sorted[j + 1] > f + 1:
                track.keyframes[f + 1] = Keyframe(None, outside=True)      # a gap: the track leaves
        # promote every row the keyframes do not reproduce
        for f in frames_sorted:
            box, fl, vi = mine[f]
            got = track.box_at(f)
            if got is None or got[0] != box or (not got[1] and (fl != got[2].flag or vi != got[2].visibility)):
                track.keyframes[f] = Keyframe(box, False, fl, vi)
        doc.tracks[tid] = track
    return doc


def document_to_gt(doc: Document) -> tuple[MotTable, list[sidecars.TrackInfo], np.ndarray]:
    """The gt rows (every box), the track labels and the keyframes (frame, id) of a document."""
    frames, ids, boxes, flags, vis, keys = [], [], [], [], [], []
    for tid in sorted(doc.tracks):
        t = doc.tracks[tid]
        for f in t.frames():
            box, is_key, key = t.box_at(f)
            frames.append(f)
            ids.append(tid)
            boxes.append(box.as_tuple())
            flags.append(key.flag)
            vis.append(key.visibility)
            if is_key:
                keys.append((f, tid))
    gt = MotTable.gt(np.asarray(frames, dtype=np.int64), np.asarray(ids, dtype=np.int64),
                     np.asarray(boxes, dtype=float).reshape(-1, 4), flag=np.asarray(flags), visibility=np.asarray(vis))
    tracks = [sidecars.TrackInfo(t.id, t.orientation, t.cylinder_id, t.note) for t in doc.tracks.values()]
    return gt, tracks, np.asarray(keys, dtype=np.int64).reshape(-1, 2)


def load_document(seq: str | Path | SequenceFolder) -> Document:
    """The document of a sequence folder: its ``gt/`` if present, else empty."""
    folder = seq if isinstance(seq, SequenceFolder) else SequenceFolder(seq)
    info = folder.info
    if not folder.has_gt():
        return Document(info.length, info.width, info.height)
    gt = folder.read_gt()
    tracks_csv = folder.path / "gt" / "tracks.csv"
    tracks = folder.read_tracks() if tracks_csv.exists() else []
    keys_csv = folder.path / "gt" / "keyframes.csv"
    keyframes = folder.read_keyframes() if keys_csv.exists() else None
    return document_from_gt(gt, tracks, keyframes, frames=info.length, width=info.width, height=info.height)


def save_document(doc: Document, seq: str | Path | SequenceFolder) -> None:
    """Write ``gt/`` (each file atomically) and remove the autosave it supersedes."""
    folder = seq if isinstance(seq, SequenceFolder) else SequenceFolder(seq)
    gt, tracks, keys = document_to_gt(doc)
    folder.write_gt(gt, tracks, keyframes=keys)
    autosave_path(folder).unlink(missing_ok=True)


def autosave_path(seq: str | Path | SequenceFolder) -> Path:
    path = seq.path if isinstance(seq, SequenceFolder) else Path(seq)
    return path / "gt" / AUTOSAVE_NAME


def document_to_json(doc: Document) -> dict:
    """The whole document (keyframes, labels) as a JSON-ready dict; :func:`document_from_json` inverts it."""
    tracks = []
    for tid in sorted(doc.tracks):
        t = doc.tracks[tid]
        tracks.append({"id": t.id, "orientation": t.orientation, "cylinder_id": t.cylinder_id, "note": t.note,
                       "keyframes": [[int(f), None if k.box is None else [float(v) for v in k.box.as_tuple()],
                                      bool(k.outside), int(k.flag), float(k.visibility)]
                                     for f, k in sorted(t.keyframes.items())]})
    return {"format": 1, "saved": time.time(), "frames": doc.frames, "width": doc.width, "height": doc.height,
            "tracks": tracks}


def autosave(doc: Document, seq: str | Path | SequenceFolder) -> Path:
    """Write the document to the autosave file atomically (temporary file, fsync, rename)."""
    path = autosave_path(seq)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(document_to_json(doc), f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def read_autosave(seq: str | Path | SequenceFolder) -> Document | None:
    """The autosaved document, or None when there is none (or it is unreadable)."""
    path = autosave_path(seq)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return document_from_json(data)


def document_from_json(data: dict) -> Document:
    """The document :func:`document_to_json` wrote."""
    doc = Document(data["frames"], data["width"], data["height"])
    for t in data["tracks"]:
        track = Track(int(t["id"]), t["orientation"], t["cylinder_id"], t["note"])
        for f, box, outside, flag, vis in t["keyframes"]:
            track.keyframes[int(f)] = Keyframe(None if box is None else Box(*box), bool(outside), int(flag),
                                               float(vis))
        doc.tracks[track.id] = track
    return doc

