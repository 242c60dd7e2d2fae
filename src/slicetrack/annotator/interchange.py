"""Ground truth in and out of other tools, and other tools' boxes as proposals.

* :func:`export_mot_folder` writes a standard MOTChallenge sequence (``seqinfo.ini``, ``gt/gt.txt``
  in the 9-column MOT16/17 layout, ``gt/labels.txt``) that TrackEval's MotChallenge2DBox and
  py-motmetrics read; the orientation travels in ``gt/tracks.csv`` beside it.
* :func:`export_cvat_zip` writes the archive CVAT's "MOT 1.1" import takes (``gt/gt.txt``,
  ``gt/labels.txt``), with ``gt/tracks.csv`` for our own round trip.
* :func:`import_mot` reads any MOT gt or result file (9 or 10 columns) as tracks.
* :class:`ImportedBoxes` holds a detection file or another tracker's result as proposals that a
  person accepts (they become tracks) or rejects, box by box or track by track.
"""

from __future__ import annotations

import csv
import io
import shutil
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from slicetrack.annotator.model import Box, Document
from slicetrack.annotator.storage import document_from_gt, document_to_gt
from slicetrack.datasets import sidecars
from slicetrack.datasets.mot import MotTable, format_value, read_mot, write_mot
from slicetrack.datasets.sequence import SeqInfo, write_seqinfo

__all__ = ["export_mot_folder", "export_cvat_zip", "import_mot", "ImportedBoxes", "load_imported"]


def export_mot_folder(doc: Document, out: str | Path, *, name: str, frame_rate: int = 10) -> Path:
    """Write ``out/name/`` as a MOTChallenge sequence with this document's gt.

    Returns
    -------
    Path
        The sequence folder written.
    """
    seq = Path(out) / name
    (seq / "gt").mkdir(parents=True, exist_ok=True)
    write_seqinfo(seq / "seqinfo.ini", SeqInfo(name, doc.frames, doc.width, doc.height, frame_rate))
    gt, tracks, _ = document_to_gt(doc)
    write_mot(seq / "gt" / "gt.txt", gt.sorted())
    sidecars.write_labels(seq / "gt" / "labels.txt")
    sidecars.write_tracks(seq / "gt" / "tracks.csv", tracks)
    return seq


def export_cvat_zip(doc: Document, path: str | Path) -> Path:
    """Write the zip CVAT imports as "MOT 1.1"."""
    path = Path(path)
    gt, tracks, _ = document_to_gt(doc)
    text = "".join(",".join(format_value(x) for x in row) + "\n" for row in gt.sorted().values)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("id", "orientation", "cylinder_id", "note"))
    w.writerows((t.id, t.orientation, "" if t.cylinder_id is None else t.cylinder_id, t.note) for t in tracks)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("gt/gt.txt", text)
        z.writestr("gt/labels.txt", "ingredient\n")
        z.writestr("gt/tracks.csv", buf.getvalue())
    shutil.move(tmp, path)
    return path


def import_mot(path: str | Path, *, frames: int, width: int, height: int) -> Document:
    """Tracks from a MOT gt or result file (every row a keyframe); ``tracks.csv`` beside it is read."""
    path = Path(path)
    table = read_mot(path, kind="results" if _looks_like_results(path) else "gt")
    labels_csv = path.with_name("tracks.csv")
    labels = sidecars.read_tracks(labels_csv) if labels_csv.exists() else []
    if table.layout == 10:     # results layout: conf in column 7, no flag/visibility
        table = MotTable.gt(table.frame, table.ids, table.boxes)
    return document_from_gt(table, labels, None, frames=frames, width=width, height=height)


def _looks_like_results(path: Path) -> bool:
    with open(path, encoding="utf-8", errors="replace") as f:
        first = f.readline()
    return len(first.split(",")) == 10


@dataclass
class ImportedBoxes:
    """Boxes from another file shown as proposals: each has a group (a result track id, or a
    running number for detections) and a score.

    Attributes
    ----------
    source : str
    by_frame : dict of int to list of (group, Box, score)
    """

    source: str
    by_frame: dict[int, list[tuple[int, Box, float]]] = field(default_factory=dict)
    is_tracks: bool = False

    def __len__(self) -> int:
        return sum(len(v) for v in self.by_frame.values())

    def in_frame(self, frame: int) -> list[tuple[int, Box, float]]:
        return self.by_frame.get(frame, [])

    def group(self, group: int) -> dict[int, Box]:
        """Every box of a group, by frame."""
        return {f: b for f, rows in self.by_frame.items() for g, b, _ in rows if g == group}

    def remove_group(self, group: int) -> None:
        for f in list(self.by_frame):
            self.by_frame[f] = [r for r in self.by_frame[f] if r[0] != group]
            if not self.by_frame[f]:
                del self.by_frame[f]


def load_imported(path: str | Path) -> ImportedBoxes:
    """``det/det.txt`` (ids -1: every box its own group) or a tracker's result (grouped by id)."""
    path = Path(path)
    table = read_mot(path, kind="det")
    ids = table.ids
    is_tracks = bool(len(ids)) and bool((ids >= 1).all())
    scores = table.column("conf") if table.layout == 10 else table.column("flag")
    out = ImportedBoxes(str(path), is_tracks=is_tracks)
    for k in range(len(table)):
        group = int(ids[k]) if is_tracks else k + 1
        out.by_frame.setdefault(int(table.frame[k]), []).append(
            (group, Box(*map(float, table.boxes[k])), float(scores[k])))
    return out

