"""Regenerate the README's pictures into docs/ (a documented command, not a test).

    .venv/bin/python docs/make_figures.py [--large]

Writes docs/demo_contact_sheet.png, docs/patches.png, and for each preset docs/scene_<preset>.png
(the scene preview) and docs/slices_<preset>.png (a contact sheet of its z slices with the gt boxes).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from slicetrack.cli import main as cli
from slicetrack.datasets import SequenceFolder

DOCS = Path(__file__).resolve().parent


def slices_with_boxes(seq: Path, out: Path, n: int = 8, crop: int = 700) -> None:
    folder = SequenceFolder(seq)
    gt = folder.read_gt()
    frames = np.unique(gt.frame[gt.column("flag") == 1])
    counts = np.array([(gt.frame == f).sum() for f in frames])
    picks = frames[np.argsort(-counts)[:n]]
    tiles = []
    for f in sorted(picks):
        img = folder.read_image(int(f))
        rows = gt.in_frame(int(f))
        # crop around the boxes so thin pipes stay visible
        b = rows.boxes
        cx = int(np.median(b[:, 0] + b[:, 2] / 2))
        cy = int(np.median(b[:, 1] + b[:, 3] / 2))
        x0 = int(np.clip(cx - crop // 2, 0, max(0, img.shape[1] - crop)))
        y0 = int(np.clip(cy - crop // 2, 0, max(0, img.shape[0] - crop)))
        view = cv2.cvtColor(255 - img[y0:y0 + crop, x0:x0 + crop], cv2.COLOR_GRAY2BGR)
        view = cv2.erode(view, np.ones((2, 2), np.uint8))
        for (l, t, w, h), flag in zip(b, rows.column("flag")):
            colour = (40, 160, 40) if flag == 1 else (160, 160, 160)
            cv2.rectangle(view, (int(l) - 1 - x0, int(t) - 1 - y0), (int(l + w) - x0, int(t + h) - y0), colour, 2)
        canvas = np.full((crop, crop, 3), 255, np.uint8)
        canvas[: view.shape[0], : view.shape[1]] = view
        tile = cv2.resize(canvas, (340, 340), interpolation=cv2.INTER_AREA)
        cv2.putText(tile, f"frame {int(f)}: {len(rows)} ingredients", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (30, 30, 30), 1, cv2.LINE_AA)
        cv2.rectangle(tile, (0, 0), (339, 339), (200, 200, 200), 1)
        tiles.append(tile)
    blank = np.full((340, 340, 3), 255, np.uint8)
    rows_img = [np.concatenate(tiles[i:i + 4] + [blank] * (4 - len(tiles[i:i + 4])), axis=1)
                for i in range(0, len(tiles), 4)]
    cv2.imwrite(str(out), np.concatenate(rows_img, axis=0))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--large", action="store_true", help="also the large preset (about two minutes)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    cli(["demo", "-o", str(tmp / "demo"), "-q"])
    shutil.copy(tmp / "demo" / "contact_sheet.png", DOCS / "demo_contact_sheet.png")
    cli(["synth", "patches", "-o", str(tmp / "patches"), "--cylinders", "20", "--per-cylinder", "10", "-q"])
    shutil.copy(tmp / "patches" / "contact_sheet.png", DOCS / "patches.png")
    for preset in ["small", "medium"] + (["large"] if args.large else []):
        scene, seq = tmp / f"scene-{preset}", tmp / f"seq-{preset}"
        cli(["synth", "scene", "--preset", preset, "--seed", "1", "-o", str(scene), "-q"])
        cli(["synth", "sequence", str(scene), "-o", str(seq), "-q"])
        img = cv2.imread(str(scene / "preview.png"))
        cv2.imwrite(str(DOCS / f"scene_{preset}.png"), cv2.resize(img, (img.shape[1] * 2 // 3, img.shape[0] * 2 // 3),
                                                                   interpolation=cv2.INTER_AREA))
        slices_with_boxes(seq, DOCS / f"slices_{preset}.png")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
