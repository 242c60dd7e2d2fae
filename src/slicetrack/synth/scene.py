"""``slicetrack synth scene``: a synthetic plant written as the contract's scene folder.

``DIR/cloud.ply`` (x, y, z, int ``instance``, uint8 ``semantic``), ``DIR/scene.json`` (the truth
cylinders, the distractors, noise, seed, preset, units and how it was scanned) and
``DIR/preview.png`` (top and side views, truth cylinders in colour). The folder is staged and
renamed into place, so a failure leaves nothing half-written.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from slicetrack.datasets.ply import PlyReader
from slicetrack.datasets.sequence import staged_folder
from slicetrack.synth.layout import lay_out
from slicetrack.synth.presets import get_preset
from slicetrack.synth.primitives import SEMANTIC
from slicetrack.synth.scan import ScanParams, scan_layout

__all__ = ["generate_scene", "render_preview", "SCENE_FORMAT"]

SCENE_FORMAT = 1


def _palette(n: int) -> np.ndarray:
    """n distinct BGR colours (golden-angle hues), index 0 grey."""
    hues = (np.arange(n) * 137.508) % 180
    hsv = np.stack([hues, np.full(n, 200), np.full(n, 230)], axis=1).astype(np.uint8)[None]
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0]
    bgr[0] = (190, 190, 190)
    return bgr


def render_preview(ply: str | Path, out: str | Path, *, size: np.ndarray, instances: int, px: int = 900,
                   chunk_points: int = 4_000_000) -> Path:
    """Top (x-y) and side (x-z) views of a scene cloud, truth cylinders coloured by instance.

    Streams the cloud, so it works on the large preset too.

    Parameters
    ----------
    ply : str or Path
        A scene cloud (x, y, z, instance).
    out : str or Path
        PNG to write.
    size : (3,) float
        Scene extent, metres.
    instances : int
        Highest instance id (for the palette).
    """
    size = np.asarray(size, float)
    scale = px / max(size[0], size[1], size[2])
    w, h_top, h_side = int(size[0] * scale) + 1, int(size[1] * scale) + 1, int(size[2] * scale) + 1
    top = np.full((h_top, w, 3), 255, np.uint8)
    side = np.full((h_side, w, 3), 255, np.uint8)
    reader = PlyReader(ply)
    colours = _palette(instances + 2)
    for part in reader.iter_record_chunks(chunk_points):
        x, y, z = (np.asarray(part[a], np.float64) for a in "xyz")
        inst = np.asarray(part["instance"])
        order = np.argsort(inst > 0, kind="stable")          # truth drawn last, on top
        x, y, z, inst = x[order], y[order], z[order], inst[order]
        c = np.clip((x * scale).astype(int), 0, w - 1)
        rt = np.clip(((size[1] - y) * scale).astype(int), 0, h_top - 1)
        rs = np.clip(((size[2] - z) * scale).astype(int), 0, h_side - 1)
        top[rt, c] = colours[inst]
        side[rs, c] = colours[inst]
    sep = np.full((8, w, 3), 255, np.uint8)
    img = np.concatenate([top, sep, side])
    cv2.putText(img, "top (x right, y up)", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (40, 40, 40), 1, cv2.LINE_AA)
    cv2.putText(img, "side (x right, z up)", (6, h_top + 8 + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (40, 40, 40), 1,
                cv2.LINE_AA)
    cv2.imwrite(str(out), img)
    return Path(out)


def generate_scene(
    out: str | Path,
    *,
    preset: str = "small",
    seed: int = 0,
    noise_percent: float = 1.0,
    density: float = 1.0,
    outliers: float = 0.002,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict:
    """Lay out, scan and write a synthetic plant.

    Parameters
    ----------
    out : str or Path
        Scene folder to create (must not exist, or be empty).
    preset : {"small", "medium", "large"}
    seed : int
        Everything follows from it: the same seed writes byte-identical files.
    noise_percent : float
        0 to 10 (DESIGN.md section 3).
    density : float
        Point-count multiplier.
    outliers : float
        Fraction of outlier points.
    progress : callable, optional

    Returns
    -------
    dict
        The ``scene.json`` document.
    """
    spec = get_preset(preset)
    params = ScanParams(points=spec.points, density=density, noise_percent=noise_percent, outliers=outliers)
    t0 = time.perf_counter()
    layout = lay_out(spec, seed=seed)
    with staged_folder(out) as stage:
        facts = scan_layout(layout, stage / "cloud.ply", params=params, seed=seed, progress=progress)
        doc = {
            "format": SCENE_FORMAT,
            "preset": spec.name,
            "seed": seed,
            "units": "m",
            "noise_percent": noise_percent,
            "density": density,
            "outlier_fraction": outliers,
            "size": list(spec.size),
            "cylinders": layout.cylinders,
            "distractors": layout.distractors,
            "stations": [np.round(s, 6).tolist() for s in layout.stations],
            "scan": facts,
            "semantic_names": {str(v): k for k, v in SEMANTIC.items()},
        }
        (stage / "scene.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
        render_preview(stage / "cloud.ply", stage / "preview.png", size=np.asarray(spec.size),
                       instances=len(layout.cylinders))
    doc["seconds"] = round(time.perf_counter() - t0, 2)
    return doc
