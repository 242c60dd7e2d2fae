"""Writing a sliced cloud as a sequence folder (images, ``seqinfo.ini``, ``slices.json``, ``points.npz``).

Frames are rendered and PNG-encoded on a small thread pool (the render loop and OpenCV's encoder
both release the GIL), into a staging folder that is renamed into place when complete.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
from slicetrack.datasets.sequence import SeqInfo, staged_folder, write_point_index, write_seqinfo
from slicetrack.errors import SequenceError
from slicetrack.slicing.params import SliceParams
from slicetrack.slicing.slicer import SliceResult

__all__ = ["write_sequence", "check_target", "PNG_COMPRESSION"]

#: zlib level for slice PNGs: 1 is several times faster than OpenCV's default 3 and slices, being
#: mostly empty, compress almost as well.
PNG_COMPRESSION = 1


def check_target(out: str | Path, *, source_hash: str | None, params: SliceParams) -> bool:
    """Whether ``out`` may receive a sequence, and whether it then replaces one.

    Returns False for a missing or empty folder, True for a folder that holds this very sequence
    (same source hash, same slicing parameters), which writing replaces.

    Raises
    ------
    SequenceError
        ``out`` is a file, holds a different sequence, or holds other files.
    """
    out = Path(out)
    if not out.exists():
        return False
    if not out.is_dir():
        raise SequenceError(f"{out}: exists and is not a folder")
    if not any(out.iterdir()):
        return False
    if not (out / "seqinfo.ini").exists() or not (out / "slices.json").exists():
        raise SequenceError(f"{out}: exists, is not empty and is not a sequence folder")
    try:
        old = json.loads((out / "slices.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        old = {}
    want = {"axis": list(params.axis), "interval": params.interval, "half_width": params.half_width,
            "pixel": params.pixel, "render": params.render.to_json()}
    same = source_hash is not None and (old.get("source") or {}).get("hash") == source_hash \
        and all(old.get(k) == v for k, v in want.items())
    if not same:
        raise SequenceError(f"{out}: already holds a different sequence (another source or slicing "
                            "parameters); choose another folder or remove it")
    return True


def write_sequence(
    result: SliceResult,
    out: str | Path,
    *,
    name: str | None = None,
    workers: int = 2,
    png_compression: int = PNG_COMPRESSION,
    progress: Callable[[str, int, int], None] | None = None,
    extras: Callable[[Path], None] | None = None,
) -> Path:
    """Write ``result`` as the sequence folder ``out``.

    Parameters
    ----------
    result : SliceResult
    out : str or Path
        Target folder. It may not exist, be empty, or hold this very sequence (same source hash and
        slicing parameters), which is then replaced. Anything else is refused.
    name : str, optional
        Sequence name for ``seqinfo.ini``; the folder name by default.
    workers : int
        Threads rendering and encoding frames.
    png_compression : int
        zlib level 0-9.
    progress : callable, optional
        ``progress("write", frames_done, frames_total)``.
    extras : callable, optional
        ``extras(folder)`` writes more files (``gt/``) into the staged folder before it is renamed
        into place, so they land together or not at all.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    SequenceError
        ``out`` holds another sequence or other files.
    """
    out = Path(out)
    m = result.mapping
    doc = m.to_json()
    replace = check_target(out, source_hash=m.source.get("hash"), params=m.params)
    info = SeqInfo(name=name or out.resolve().name, length=m.frames, width=m.width, height=m.height,
                   frame_rate=max(1, round(1.0 / m.interval)))
    params = [cv2.IMWRITE_PNG_COMPRESSION, int(png_compression)]
    with staged_folder(out, replace=replace) as stage:
        img_dir = stage / info.im_dir
        img_dir.mkdir()

        def one(frame: int) -> int:
            path = img_dir / f"{frame:06d}{info.im_ext}"
            if not cv2.imwrite(str(path), result.render(frame), params):
                raise SequenceError(f"{path}: could not write the image")
            return frame

        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            for done, _ in enumerate(pool.map(one, range(1, m.frames + 1)), start=1):
                if progress:
                    progress("write", done, m.frames)
        write_seqinfo(stage / "seqinfo.ini", info)
        (stage / "slices.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
        write_point_index(stage / "points.npz", result.offsets, result.indices)
        if extras is not None:
            extras(stage)
    return out
