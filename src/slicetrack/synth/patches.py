"""Rotated-cut ingredient patches (paper 5.2.1): ``slicetrack synth patches``.

A cutting plane starts perpendicular to a synthetic cylinder's axis, is rotated about an axis lying
in it by multiples of the angle step (0 to 90 degrees), moved from the bottom of the cylinder to its
centre by the plane step, and its rotation axis is moved across the section by the axis step. The
points within the section neighbourhood (the slicing half-width) are rendered exactly as slices are
(same pixel, same grey mapping) and cropped to their extent. A patch is ``invariant`` when the
angle between the cylinder's axis and the plane's normal is at most 70 degrees, ``variant`` above
(DESIGN.md section 3). Negatives are cut the same way from planes, boxes, spheres, I-beams, strips,
elbows, flanges, clutter and empty background.

Output (the contract's patch folder): ``DIR/img/*.png``, ``DIR/index.csv`` with
``file,label,kind,radius,angle,plane_offset,axis_offset,pixel,width,height,seed``,
``DIR/patches.json`` (the rendering and the steps, which a model checks), ``DIR/contact_sheet.png``.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from slicetrack.datasets.sequence import staged_folder
from slicetrack.errors import ParameterError, require_positive
from slicetrack.geometry.orientation import ORIENTATION_LIMIT_DEG
from slicetrack.slicing.contact_sheet import contact_sheet
from slicetrack.slicing.params import RenderSpec, axis_basis
from slicetrack.slicing.render import render_plane_points
from slicetrack.synth.cylinders import CylinderSpec, synth_cylinder
from slicetrack.synth.shapes import NEGATIVE_KINDS, sample_negative

__all__ = ["PatchParams", "Patch", "cylinder_patches", "negative_patch", "generate_patches", "INDEX_COLUMNS"]

INDEX_COLUMNS = ("file", "label", "kind", "radius", "angle", "plane_offset", "axis_offset", "pixel", "width",
                 "height", "seed")
#: Patches with fewer points are not kept (nothing to learn from).
MIN_PATCH_POINTS = 8
#: Radii of the synthetic cylinders (m) and how often each is drawn.
_RADII = np.array([0.02, 0.025, 0.03, 0.04, 0.05, 0.065, 0.08, 0.1, 0.125, 0.15, 0.2, 0.3, 0.4, 0.6, 1.0])
_RADII_W = np.array([3, 3, 4, 4, 4, 4, 4, 4, 3, 3, 3, 2, 2, 1, 1], dtype=float)


@dataclass(frozen=True)
class PatchParams:
    """The rotated cut of 5.2.1 and the rendering (7.1 defaults).

    Parameters
    ----------
    angle_step : float
        Degrees between plane rotations, > 0.
    plane_step, axis_step : float
        Metres between plane positions along the axis and rotation-axis positions across it, > 0.
    pixel, half_width : float
        As slicing; patches must be rendered like the slices they will be compared with.
    render : RenderSpec
    """

    angle_step: float = 5.0
    plane_step: float = 0.01
    axis_step: float = 0.01
    pixel: float = 0.01
    half_width: float = 0.035
    render: RenderSpec = field(default_factory=RenderSpec)

    def __post_init__(self) -> None:
        require_positive(self, ("angle_step", "plane_step", "axis_step", "pixel", "half_width"))
        if self.angle_step > 90:
            raise ParameterError(f"angle-step {self.angle_step}: must be at most 90 degrees")


@dataclass(frozen=True, eq=False)
class Patch:
    """One rendered patch and its row of ``index.csv`` (without the file name)."""

    image: np.ndarray
    label: str
    kind: str
    radius: float
    angle: float
    plane_offset: float
    axis_offset: float
    seed: int


def _cut(points: np.ndarray, normal: np.ndarray, through: np.ndarray, params: PatchParams) -> np.ndarray:
    """Render the points within half-width of the plane (normal, through) in the plane's image axes."""
    u, v, d = axis_basis(normal)
    rel = points - through
    sel = np.abs(rel @ d) <= params.half_width
    if sel.sum() < MIN_PATCH_POINTS:
        return None
    return render_plane_points(points[sel] @ u, points[sel] @ v, pixel=params.pixel, render=params.render)


def cylinder_patches(spec: CylinderSpec, *, count: int, params: PatchParams, seed: int) -> list[Patch]:
    """Up to ``count`` patches cut from one synthetic cylinder, drawn from the grid of cuts.

    Parameters
    ----------
    spec : CylinderSpec
    count : int
        Patches wanted (fewer when the grid has fewer cuts with points).
    params : PatchParams
    seed : int
        The cylinder and the choice of cuts follow from it.
    """
    rng = np.random.default_rng(seed)
    points, _ = synth_cylinder(spec, rng)
    angles = np.arange(0.0, 90.0 + 1e-9, params.angle_step)
    planes = np.arange(0.0, spec.length / 2 + 1e-9, params.plane_step)
    axes = np.arange(-spec.radius, spec.radius + 1e-9, params.axis_step)
    if len(axes) == 0:
        axes = np.zeros(1)
    # cuts drawn from the grid, half of them at variant angles (there are only a few such angles)
    by_label = [np.flatnonzero(angles <= ORIENTATION_LIMIT_DEG), np.flatnonzero(angles > ORIENTATION_LIMIT_DEG)]
    by_label = [g for g in by_label if len(g)]
    tried: set[tuple[int, int, int]] = set()
    picks = []
    for _ in range(8 * count):
        if len(picks) >= 4 * count:
            break
        group = by_label[int(rng.integers(len(by_label)))]
        cut = (int(rng.choice(group)), int(rng.integers(len(planes))), int(rng.integers(len(axes))))
        if cut not in tried:
            tried.add(cut)
            picks.append(cut)
    out = []
    for ia, ip, ix in picks:
        if len(out) >= count:
            break
        theta = math.radians(angles[ia])
        normal = np.array([0.0, -math.sin(theta), math.cos(theta)])   # rotated about the in-plane x axis
        through = np.array([0.0, axes[ix], planes[ip]])
        img = _cut(points, normal, through, params)
        if img is None:
            continue
        label = "invariant" if angles[ia] <= ORIENTATION_LIMIT_DEG else "variant"
        out.append(Patch(img, label, "cylinder", spec.radius, float(angles[ia]), float(planes[ip]),
                         float(axes[ix]), seed))
    return out


def negative_patch(kind: str, *, params: PatchParams, seed: int, density: float = 30000.0) -> Patch | None:
    """One negative patch of ``kind`` (see :data:`slicetrack.synth.shapes.NEGATIVE_KINDS`)."""
    rng = np.random.default_rng(seed)
    points, scale = sample_negative(kind, rng, density=density)
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    if kind == "empty":   # background: the few stray points of a window, whatever their depth
        u, v, _ = axis_basis(normal)
        img = render_plane_points(points @ u, points @ v, pixel=params.pixel, render=params.render)
    else:
        img = _cut(points, normal, points[rng.integers(len(points))], params) if len(points) else None
    if img is None:
        return None
    angle = math.degrees(math.acos(min(1.0, abs(normal[2]))))
    return Patch(img, "negative", kind, scale, angle, 0.0, 0.0, seed)


def _child_seed(seed: int, stream: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, stream, index]).generate_state(1)[0])


def _random_spec(rng: np.random.Generator) -> CylinderSpec:
    r = float(rng.choice(_RADII, p=_RADII_W / _RADII_W.sum()))
    length = float(rng.uniform(max(0.4, 2 * r), max(1.0, min(3.0, 8 * r + 1.0))))
    holes = int(rng.integers(1, 5)) if rng.random() < 0.3 else 0
    scanners = int(rng.choice([0, 1, 1, 1, 2, 3]))
    return CylinderSpec(radius=r, length=length, density=float(rng.uniform(8000, 60000)),
                        noise_percent=float(rng.uniform(0, 3)), holes=holes, scanners=scanners,
                        scanner_distance=float(r + rng.uniform(1.0, 8.0)))


def generate_patches(
    out: str | Path,
    *,
    cylinders: int = 60,
    per_cylinder: int = 20,
    negatives: float = 1.0,
    params: PatchParams | None = None,
    seed: int = 0,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict:
    """Write the contract's patch folder.

    Parameters
    ----------
    out : str or Path
        Folder to create.
    cylinders : int
        Synthetic cylinders (radius 0.02-1 m, intact or perforated, seen by 0-3 scanners).
    per_cylinder : int
        Patches cut from each.
    negatives : float
        Negatives per positive, spread over the negative kinds.
    params : PatchParams
    seed : int

    Returns
    -------
    dict
        Counts by label and kind.
    """
    params = params or PatchParams()
    if cylinders < 1 or per_cylinder < 1:
        raise ParameterError("cylinders and per-cylinder must be at least 1")
    if negatives < 0:
        raise ParameterError(f"negatives {negatives}: must be >= 0")
    rows, counts = [], {}
    sheet: dict[str, list] = {"invariant": [], "variant": [], "negative": []}
    with staged_folder(out) as stage:
        (stage / "img").mkdir()

        def keep(p: Patch) -> None:
            name = f"{len(rows) + 1:06d}.png"
            cv2.imwrite(str(stage / "img" / name), p.image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
            h, w = p.image.shape
            rows.append((name, p.label, p.kind, round(p.radius, 6), round(p.angle, 4), round(p.plane_offset, 6),
                         round(p.axis_offset, 6), params.pixel, w, h, p.seed))
            counts[f"{p.label}/{p.kind}"] = counts.get(f"{p.label}/{p.kind}", 0) + 1
            if len(sheet[p.label]) < 16:
                caption = f"{p.label[:3]} r{p.radius:.2f} {p.angle:.0f}" if p.kind == "cylinder" else p.kind
                sheet[p.label].append((p.image, caption))

        spec_rng = np.random.default_rng(seed)
        for i in range(cylinders):
            spec = _random_spec(spec_rng)
            for p in cylinder_patches(spec, count=per_cylinder, params=params, seed=_child_seed(seed, 0, i)):
                keep(p)
            if progress:
                progress("cylinders", i + 1, cylinders)
        n_pos = len(rows)
        kinds = list(NEGATIVE_KINDS)
        n_neg = int(round(negatives * n_pos))
        j = 0
        made = 0
        while made < n_neg and j < 4 * n_neg + 10:
            kind = kinds[j % len(kinds)]
            p = negative_patch(kind, params=params, seed=_child_seed(seed, 1, j))
            j += 1
            if p is not None:
                keep(p)
                made += 1
            if progress:
                progress("negatives", made, n_neg)
        with open(stage / "index.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(INDEX_COLUMNS)
            w.writerows(rows)
        meta = {"format": 1, "seed": seed, "cylinders": cylinders, "per_cylinder": per_cylinder,
                "negatives": negatives, "counts": counts, "patches": len(rows),
                "params": {**{k: v for k, v in asdict(params).items() if k != "render"},
                           "render": params.render.to_json(), "orientation_limit_deg": ORIENTATION_LIMIT_DEG}}
        (stage / "patches.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")
        tiles = sheet["invariant"][:8] + sheet["variant"][:8] + sheet["negative"][:16]
        if tiles:
            img = contact_sheet([t[0] for t in tiles], [t[1] for t in tiles], columns=8, tile=150)
            cv2.imwrite(str(stage / "contact_sheet.png"), img)
    return meta
