"""Figures of a detection folder for the README and the issue notes: the cloud and its cylinders in
3D (pyvista, off screen: no display needed), and slices with the tracks drawn in their MDP state.

    .venv/bin/python docs/detect_figures.py OUT [--truth truth.json] [--name NAME] [--frames 10 20 30]

Writes ``docs/detect_<name>_3d.png`` and ``docs/detect_<name>_slices.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

DOCS = Path(__file__).resolve().parent
STATE_COLOURS = {"Online": (60, 200, 60), "Offline": (0, 170, 255), "Negative": (60, 60, 230)}   # BGR


def render_3d(out: Path, path: Path, truth: Path | None) -> None:
    import pyvista as pv

    from slicetrack.datasets.clouds import read_cloud
    from slicetrack.datasets.cylinders_file import read_cylinders, read_truth_cylinders

    cloud = read_cloud(out / "labels.ply")
    labels = np.asarray(cloud.fields["cylinder"]).astype(int)
    xyz = cloud.xyz.astype(np.float64)
    org = cloud.origin
    rng = np.random.default_rng(0)
    keep = rng.choice(len(xyz), min(len(xyz), 400_000), replace=False)
    pl = pv.Plotter(off_screen=True, window_size=(1600, 1000))
    pl.set_background("white")
    bg = keep[labels[keep] == 0]
    pl.add_points(pv.PolyData(xyz[bg]), color=(0.72, 0.72, 0.72), point_size=1.5, render_points_as_spheres=False)
    fg = keep[labels[keep] > 0]
    if len(fg):
        pc = pv.PolyData(xyz[fg])
        pc["id"] = labels[fg] % 20
        pl.add_points(pc, scalars="id", cmap="tab20", point_size=2.5, show_scalar_bar=False)
    for row in read_cylinders(out / "cylinders.json"):
        p0, p1 = np.asarray(row["p0"]) - org, np.asarray(row["p1"]) - org
        c = pv.Cylinder(center=(p0 + p1) / 2, direction=p1 - p0, radius=row["radius"],
                        height=float(np.linalg.norm(p1 - p0)), resolution=24)
        pl.add_mesh(c, color=(0.85, 0.25, 0.2), opacity=0.45)
    if truth is not None:
        for row in read_truth_cylinders(truth):
            p0, p1 = np.asarray(row["p0"]) - org, np.asarray(row["p1"]) - org
            line = pv.Line(p0, p1)
            pl.add_mesh(line, color=(0.1, 0.5, 0.1), line_width=3)
    pl.view_isometric()
    pl.camera.zoom(1.3)
    pl.screenshot(str(path))
    pl.close()


def slices(out: Path, path: Path, frames: list[int] | None) -> None:
    from slicetrack.datasets.sequence import SequenceFolder
    from slicetrack.datasets.sidecars import read_states

    seq = SequenceFolder(out / "seq-z")
    res = seq.read_results()
    states = {(f, i): s for f, i, s in read_states(seq.path / "results" / "states.csv")}
    props = seq.read_proposals()
    if not frames:
        busy = np.bincount(res.frame, minlength=seq.frames + 1)
        frames = sorted(np.argsort(-busy)[:4].tolist())
    tiles, names = [], []
    for f in frames:
        img = cv2.cvtColor(seq.read_image(f), cv2.COLOR_GRAY2BGR)
        for b in props.boxes[props.frame == f]:
            x0, y0 = int(b[0] - 1), int(b[1] - 1)
            cv2.rectangle(img, (x0, y0), (x0 + int(b[2]), y0 + int(b[3])), (150, 150, 150), 1)
        rows = res.in_frame(f)
        for i, b in zip(rows.ids, rows.boxes):
            col = STATE_COLOURS.get(states.get((f, int(i)), "Online"), (255, 255, 255))
            x0, y0 = int(round(b[0] - 1)), int(round(b[1] - 1))
            cv2.rectangle(img, (x0 - 2, y0 - 2), (x0 + int(round(b[2])) + 2, y0 + int(round(b[3])) + 2), col, 2)
            cv2.putText(img, str(int(i)), (x0, max(10, y0 - 5)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1)
        tiles.append(img)
        names.append(f"frame {f}: {len(rows)} tracks (green Online, orange Offline); grey: proposals")
    cv2.imwrite(str(path), grid(tiles, names))


def grid(tiles: list[np.ndarray], names: list[str], *, width: int = 760, columns: int = 2) -> np.ndarray:
    """Colour tiles on a grid with a caption under each."""
    cells = []
    for img, name in zip(tiles, names):
        h = int(round(img.shape[0] * width / img.shape[1]))
        small = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
        cap = np.full((26, width, 3), 255, np.uint8)
        cv2.putText(cap, name, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        cells.append(np.vstack([small, cap]))
    hmax = max(c.shape[0] for c in cells)
    cells = [np.vstack([c, np.full((hmax - c.shape[0], width, 3), 255, np.uint8)]) for c in cells]
    while len(cells) % columns:
        cells.append(np.full_like(cells[0], 255))
    rows = [np.hstack(cells[i:i + columns]) for i in range(0, len(cells), columns)]
    return np.vstack(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="detection output folder")
    ap.add_argument("--truth", default=None)
    ap.add_argument("--name", default=None)
    ap.add_argument("--frames", type=int, nargs="*", default=None)
    args = ap.parse_args()
    out = Path(args.out)
    name = args.name or out.name
    render_3d(out, DOCS / f"detect_{name}_3d.png", Path(args.truth) if args.truth else None)
    slices(out, DOCS / f"detect_{name}_slices.png", args.frames)
    print(DOCS / f"detect_{name}_3d.png", DOCS / f"detect_{name}_slices.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
