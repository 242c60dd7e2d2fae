"""Sequence folders in the MOTChallenge layout (DESIGN.md section 3).

::

    SEQ/seqinfo.ini   [Sequence] with exactly name, imDir, frameRate, seqLength, imWidth, imHeight, imExt
    SEQ/img1/000001.png ...
    SEQ/slices.json   the pixel <-> world mapping (read by slicetrack.slicing.SliceMapping)
    SEQ/points.npz    per-frame point indices, CSR: offsets (L + 1), indices
    SEQ/gt/  SEQ/det/  SEQ/results/

Standard files stay standard so TrackEval, py-motmetrics and CVAT read them; our metadata never goes
into ``seqinfo.ini``. Folders are written into a staging folder beside the target and renamed into
place, so a failure leaves no half-written sequence.
"""

from __future__ import annotations

import configparser
import contextlib
import json
import os
import shutil
import tempfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.lib import format as npy_format

from slicetrack.datasets import sidecars
from slicetrack.datasets.mot import MotTable, read_mot, write_mot
from slicetrack.errors import SequenceError

__all__ = ["SeqInfo", "SequenceFolder", "read_seqinfo", "write_seqinfo", "staged_folder",
           "write_point_index", "read_point_index", "SEQINFO_KEYS"]

#: The keys of ``seqinfo.ini``, in the order MOTChallenge writes them.
SEQINFO_KEYS = ("name", "imDir", "frameRate", "seqLength", "imWidth", "imHeight", "imExt")


@dataclass(frozen=True)
class SeqInfo:
    """The ``[Sequence]`` section of ``seqinfo.ini``."""

    name: str
    length: int
    width: int
    height: int
    frame_rate: int = 10
    im_dir: str = "img1"
    im_ext: str = ".png"

    def __post_init__(self) -> None:
        if not self.name or any(c in self.name for c in "\n\r="):
            raise SequenceError(f"sequence name {self.name!r} is empty or holds a newline or '='")
        for key in ("length", "width", "height", "frame_rate"):
            if int(getattr(self, key)) < 0:
                raise SequenceError(f"seqinfo {key} {getattr(self, key)} is negative")


def read_seqinfo(path: str | Path) -> SeqInfo:
    """Read ``seqinfo.ini`` (the file or its folder), requiring the seven keys."""
    path = Path(path)
    if path.is_dir():
        path = path / "seqinfo.ini"
    if not path.exists():
        raise SequenceError(f"{path}: no such file (not a sequence folder)")
    ini = configparser.ConfigParser(interpolation=None)
    ini.optionxform = str  # keep MOT's camelCase keys
    try:
        ini.read(path, encoding="utf-8")
    except configparser.Error as exc:
        raise SequenceError(f"{path}: malformed ({exc.message.splitlines()[0]})") from None
    if "Sequence" not in ini:
        raise SequenceError(f"{path}: no [Sequence] section")
    sec = ini["Sequence"]
    missing = [k for k in SEQINFO_KEYS if k not in sec]
    if missing:
        raise SequenceError(f"{path}: missing keys {missing}")
    try:
        return SeqInfo(name=sec["name"], length=int(sec["seqLength"]), width=int(sec["imWidth"]),
                       height=int(sec["imHeight"]), frame_rate=int(float(sec["frameRate"])),
                       im_dir=sec["imDir"], im_ext=sec["imExt"])
    except ValueError as exc:
        raise SequenceError(f"{path}: {exc}") from None


def write_seqinfo(path: str | Path, info: SeqInfo) -> Path:
    """Write ``seqinfo.ini`` with exactly the seven MOTChallenge keys."""
    path = Path(path)
    if path.is_dir():
        path = path / "seqinfo.ini"
    values = (info.name, info.im_dir, info.frame_rate, info.length, info.width, info.height, info.im_ext)
    text = "[Sequence]\n" + "".join(f"{k}={v}\n" for k, v in zip(SEQINFO_KEYS, values))
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def write_point_index(path: str | Path, offsets: np.ndarray, indices: np.ndarray) -> Path:
    """Write ``points.npz`` (uncompressed: it is read often and compresses poorly).

    The members are those ``np.savez`` writes, byte for byte, written 1 MB at a time: ``np.savez``
    copies 16 MB at a time (0.14 times the xyz array of a 10 M point cloud, at the slicing's peak).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, arr in (("offsets", np.asarray(offsets, dtype=np.int64)), ("indices", np.asarray(indices))):
            arr = np.ascontiguousarray(arr).reshape(-1)
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                npy_format.write_array_header_1_0(f, npy_format.header_data_from_array_1_0(arr))
                step = max(1, (1 << 20) // max(arr.itemsize, 1))
                for s in range(0, len(arr), step):
                    f.write(memoryview(arr[s:s + step]).cast("B"))
    os.replace(tmp, path)
    return path


def read_point_index(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(offsets, indices)`` of ``points.npz``, checked for consistency."""
    path = Path(path)
    if not path.exists():
        raise SequenceError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            offsets, indices = z["offsets"], z["indices"]
    except (KeyError, ValueError, OSError) as exc:
        raise SequenceError(f"{path}: not a point index ({exc})") from None
    if offsets.ndim != 1 or len(offsets) < 1 or offsets[0] != 0 or np.any(np.diff(offsets) < 0) \
            or offsets[-1] != len(indices):
        raise SequenceError(f"{path}: offsets are not a valid CSR over {len(indices)} indices")
    return offsets, indices


@contextlib.contextmanager
def staged_folder(target: str | Path, *, replace: bool = False) -> Iterator[Path]:
    """Write a folder atomically: yield a staging folder beside ``target``, rename it on success.

    Parameters
    ----------
    target : str or Path
        The folder to create. It must not exist unless ``replace`` or it is empty.
    replace : bool
        Swap out an existing ``target`` (only after the new one is complete).

    On an exception the staging folder is removed and ``target`` is left as it was.
    """
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise SequenceError(f"{target}: exists and is not a folder")
    if target.exists() and any(target.iterdir()) and not replace:
        raise SequenceError(f"{target}: folder exists and is not empty")
    target.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".staging", dir=target.parent))
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.{os.getpid()}.old")
        os.replace(target, old)
    os.replace(stage, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


class SequenceFolder:
    """A sequence folder on disk: its images, mapping, point index and MOT files.

    Parameters
    ----------
    path : str or Path
        The folder; ``seqinfo.ini`` must exist. Folders written by other tools (a MOTChallenge
        sequence) open too: the slicing files are then absent.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise SequenceError(f"{self.path}: no such folder")
        self.info = read_seqinfo(self.path)

    def __repr__(self) -> str:
        return f"SequenceFolder({str(self.path)!r}, frames={self.info.length})"

    # ------------------------------------------------------------------ images
    @property
    def frames(self) -> int:
        """Number of frames (``seqLength``)."""
        return self.info.length

    def image_path(self, frame: int) -> Path:
        """Path of frame ``frame`` (1-based) image."""
        if not 1 <= frame <= self.info.length:
            raise SequenceError(f"{self.path}: frame {frame} outside 1..{self.info.length}")
        return self.path / self.info.im_dir / f"{frame:06d}{self.info.im_ext}"

    def read_image(self, frame: int) -> np.ndarray:
        """The 8-bit image of a frame, (height, width) uint8."""
        import cv2

        p = self.image_path(frame)
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise SequenceError(f"{p}: missing or unreadable image")
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        return img

    def check_images(self) -> list[int]:
        """Frames whose image file is missing (empty when complete)."""
        return [i for i in range(1, self.info.length + 1) if not self.image_path(i).exists()]

    # ------------------------------------------------------------------ slicing files
    def slices_json(self) -> dict:
        """The raw ``slices.json`` document (``SliceMapping.from_json`` reads it)."""
        p = self.path / "slices.json"
        if not p.exists():
            raise SequenceError(f"{p}: no such file (the sequence was not made by slicing)")
        try:
            return json.loads(p.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise SequenceError(f"{p}: malformed JSON ({exc})") from None

    def point_index(self) -> tuple[np.ndarray, np.ndarray]:
        """``(offsets, indices)`` of ``points.npz``; frame ``i`` owns ``indices[offsets[i-1]:offsets[i]]``."""
        offsets, indices = read_point_index(self.path / "points.npz")
        if len(offsets) != self.info.length + 1:
            raise SequenceError(f"{self.path / 'points.npz'}: {len(offsets) - 1} frames, "
                                f"seqinfo.ini says {self.info.length}")
        return offsets, indices

    # ------------------------------------------------------------------ gt/
    def has_gt(self) -> bool:
        return (self.path / "gt" / "gt.txt").exists()

    def read_gt(self) -> MotTable:
        """``gt/gt.txt``."""
        return read_mot(self.path / "gt" / "gt.txt", kind="gt")

    def read_tracks(self) -> list[sidecars.TrackInfo]:
        """``gt/tracks.csv``."""
        return sidecars.read_tracks(self.path / "gt" / "tracks.csv")

    def read_keyframes(self) -> np.ndarray:
        """``gt/keyframes.csv`` as (n, 2) ``frame, id``; empty when the file is absent."""
        p = self.path / "gt" / "keyframes.csv"
        return sidecars.read_keyframes(p) if p.exists() else np.zeros((0, 2), dtype=np.int64)

    def write_gt(self, gt: MotTable, tracks: list[sidecars.TrackInfo], *,
                 keyframes: np.ndarray | None = None) -> None:
        """Write ``gt/`` (gt.txt, labels.txt, tracks.csv and, when given, keyframes.csv).

        Raises
        ------
        SequenceError
            A row's frame is outside the sequence, or a track id has no row in ``tracks``.
        """
        if gt.layout != 9:
            raise SequenceError("gt.txt uses the 9-column layout")
        if len(gt):
            if gt.frame.min() < 1 or gt.frame.max() > self.frames:
                raise SequenceError(f"gt frames {gt.frame.min()}..{gt.frame.max()} outside 1..{self.frames}")
            unknown = set(gt.ids.tolist()) - {t.id for t in tracks}
            if unknown:
                raise SequenceError(f"gt track ids without a row in tracks.csv: {sorted(unknown)[:10]}")
        d = self.path / "gt"
        write_mot(d / "gt.txt", gt.sorted())
        sidecars.write_labels(d / "labels.txt")
        sidecars.write_tracks(d / "tracks.csv", tracks)
        if keyframes is not None:
            sidecars.write_keyframes(d / "keyframes.csv", keyframes)

    # ------------------------------------------------------------------ det/
    def read_det(self) -> MotTable:
        """``det/det.txt``."""
        return read_mot(self.path / "det" / "det.txt", kind="det")

    def read_proposals(self) -> sidecars.Proposals:
        """``det/proposals.csv``."""
        return sidecars.read_proposals(self.path / "det" / "proposals.csv")

    def write_det(self, proposals: sidecars.Proposals) -> None:
        """Write ``det/det.txt`` and ``det/proposals.csv``: the same rows in the same order."""
        d = self.path / "det"
        write_mot(d / "det.txt", MotTable.detections(proposals.frame, proposals.boxes, proposals.scores))
        sidecars.write_proposals(d / "proposals.csv", proposals)

    # ------------------------------------------------------------------ results/
    def read_results(self) -> MotTable:
        """``results/tracks.txt``."""
        return read_mot(self.path / "results" / "tracks.txt", kind="results")

    def write_results(self, table: MotTable, tracks: list[sidecars.ResultTrack],
                      states: list[tuple[int, int, str]]) -> None:
        """Write ``results/tracks.txt``, ``tracks.csv`` and ``states.csv``."""
        d = self.path / "results"
        write_mot(d / "tracks.txt", table.sorted())
        sidecars.write_result_tracks(d / "tracks.csv", tracks)
        sidecars.write_states(d / "states.csv", states)
