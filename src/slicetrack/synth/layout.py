"""Laying out a synthetic process plant: what stands where, before any point is scanned.

A plant is a floor and a wall; a steel pipe rack (I-beam columns and beams, part-platforms, stairs)
carrying bundles of parallel pipes on each level; vertical vessels and columns, horizontal drums,
spherical tanks and pumps; pipe runs that leave equipment nozzles or start in free space and walk
in vertical, horizontal and oblique directions, turning through elbows, narrowing through reducers,
split by flanges and branching at tees; cable trays and clutter. Solids are kept apart by a voxel
occupancy. The truth is every straight cylindrical segment (pipe runs between fittings, vessel,
drum and column shells); every other solid is a distractor with instance 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slicetrack.geometry.sampling import orthonormal_frame
from slicetrack.synth.occupancy import Occupancy
from slicetrack.synth.presets import ScenePreset
from slicetrack.synth.primitives import PrimitiveTable

__all__ = ["Layout", "lay_out", "PIPE_RADII"]

#: Pipe radii (m) and how common each is.
PIPE_RADII = np.array([0.02, 0.025, 0.03, 0.04, 0.05, 0.065, 0.08, 0.1, 0.125, 0.15, 0.2, 0.25, 0.3, 0.4])
_RADIUS_WEIGHTS = np.array([4, 4, 6, 6, 7, 6, 6, 6, 4, 4, 3, 2, 2, 1], dtype=float)
_AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)


@dataclass
class Layout:
    """A laid-out plant.

    Attributes
    ----------
    table : PrimitiveTable
        Every solid.
    cylinders : list of dict
        The truth: ``id`` (= instance), ``kind``, ``p0``, ``p1``, ``radius``, ``holes``.
    distractors : list of dict
        ``kind`` and parameters of everything else.
    stations : list of (3,) arrays
        Scanner positions.
    size : (3,) float64
    """

    table: PrimitiveTable = field(default_factory=PrimitiveTable)
    cylinders: list[dict] = field(default_factory=list)
    distractors: list[dict] = field(default_factory=list)
    stations: list[np.ndarray] = field(default_factory=list)
    size: np.ndarray = field(default_factory=lambda: np.zeros(3))

    # ------------------------------------------------------------------ recording
    def truth_tube(self, p0, p1, radius: float, kind: str, rng: np.random.Generator | None, *,
                   perforate: float = 0.0) -> int:
        """Add a truth cylinder (with random holes at probability ``perforate``; none and no random
        draw without ``rng``); returns its id."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        length = float(np.linalg.norm(p1 - p0))
        holes = []
        if rng is not None and rng.random() < perforate and length > 0.3:
            for _ in range(int(rng.integers(1, 5))):
                holes.append((float(rng.uniform(0.1, 0.9) * length), float(rng.uniform(0, 2 * np.pi * radius)),
                              float(rng.uniform(0.03, min(0.4, 0.25 * length))),
                              float(rng.uniform(0.2, 0.6) * np.pi * radius)))
        ident = len(self.cylinders) + 1
        self.table.tube(p0, p1, radius, instance=ident, semantic=kind, holes=holes)
        self.cylinders.append({"id": ident, "kind": kind, "p0": p0.round(6).tolist(), "p1": p1.round(6).tolist(),
                               "radius": round(float(radius), 6), "length": round(length, 6),
                               "holes": len(holes)})
        return ident

    def distractor(self, kind: str, **params) -> None:
        """Record a distractor (its solids are added by the caller)."""
        clean = {k: (np.round(np.asarray(v, float), 6).tolist() if isinstance(v, (np.ndarray, list, tuple))
                     else (round(float(v), 6) if isinstance(v, (float, np.floating)) else v))
                 for k, v in params.items()}
        self.distractors.append({"kind": kind, **clean})


# ---------------------------------------------------------------------- building blocks
def _ibeam(lay: Layout, p0, p1, *, depth: float, width: float, up=(0, 0, 1), kind: str = "ibeam") -> None:
    """An I-beam from p0 to p1: a web and two flanges, as three boxes."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    a = (p1 - p0) / np.linalg.norm(p1 - p0)
    up = np.asarray(up, float)
    if abs(a @ up) > 0.9:
        up = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    h = up - (up @ a) * a
    h /= np.linalg.norm(h)
    s = np.cross(a, h)
    half_len = np.linalg.norm(p1 - p0) / 2
    c = (p0 + p1) / 2
    t = 0.012
    axes = np.stack([a, s, h])
    lay.table.box(c, (half_len, t / 2, depth / 2 - t), axes, semantic=kind)                 # web
    lay.table.box(c + h * (depth / 2 - t / 2), (half_len, width / 2, t / 2), axes, semantic=kind)
    lay.table.box(c - h * (depth / 2 - t / 2), (half_len, width / 2, t / 2), axes, semantic=kind)
    lay.distractor(kind, p0=p0, p1=p1, depth=depth, width=width)


def _elbow(lay: Layout, corner, a, b, radius: float, bend: float) -> tuple[np.ndarray, np.ndarray]:
    """An elbow turning from direction a to b at ``corner``, as chord tubes of a torus section.

    Returns the points where it meets the incoming and the outgoing straight pipe.
    """
    theta = math.acos(float(np.clip(a @ b, -1, 1)))
    tan_len = bend * math.tan(theta / 2)
    start = corner - a * tan_len
    end = corner + b * tan_len
    n = b - (b @ a) * a
    n /= np.linalg.norm(n)
    centre = start + n * bend
    m = max(3, int(math.ceil(math.degrees(theta) / 15)))
    phis = np.linspace(0, theta, m + 1)
    arc = centre + bend * (-np.cos(phis)[:, None] * n + np.sin(phis)[:, None] * a)
    for q0, q1 in zip(arc[:-1], arc[1:]):
        lay.table.tube(q0, q1, radius, semantic="elbow")
    lay.distractor("elbow", corner=corner, radius=radius, bend_radius=bend, angle_deg=math.degrees(theta),
                   d_in=a, d_out=b)
    return start, end


def _flange(lay: Layout, centre, axis, radius: float) -> float:
    """A pair of bolted flanges centred at ``centre``; returns its length along the axis."""
    axis = np.asarray(axis, float)
    r_f = radius + max(0.025, 0.6 * radius)
    length = max(0.04, 0.5 * radius)
    p0, p1 = centre - axis * length / 2, centre + axis * length / 2
    lay.table.tube(p0, p1, r_f, semantic="flange")
    lay.table.disc(p0, axis, r_f, r_in=radius, semantic="flange", noise_radius=r_f)
    lay.table.disc(p1, axis, r_f, r_in=radius, semantic="flange", noise_radius=r_f)
    lay.distractor("flange", centre=centre, axis=axis, radius=r_f, pipe_radius=radius, length=length)
    return length


def _pick_radius(rng: np.random.Generator, max_radius: float = 0.4) -> float:
    ok = PIPE_RADII <= max_radius + 1e-9
    w = _RADIUS_WEIGHTS * ok
    return float(rng.choice(PIPE_RADII, p=w / w.sum()))


def _perpendicular_dirs(d: np.ndarray) -> np.ndarray:
    return np.array([a for a in _AXES if abs(a @ d) < 1e-9])


# ---------------------------------------------------------------------- the plant
def _floor_and_wall(lay: Layout, size) -> None:
    X, Y, Z = size
    lay.table.aabox((-0.5, -0.5, -0.3), (X + 0.5, Y + 0.5, 0.0), semantic="floor")
    lay.distractor("floor", lo=(-0.5, -0.5, -0.3), hi=(X + 0.5, Y + 0.5, 0.0))
    lay.table.aabox((0.0, Y + 0.5, 0.0), (X * 0.6, Y + 0.8, min(Z, 8.0)), semantic="wall")
    lay.distractor("wall", lo=(0.0, Y + 0.5, 0.0), hi=(X * 0.6, Y + 0.8, min(Z, 8.0)))


def _rack(lay: Layout, occ: Occupancy, preset: ScenePreset, rng: np.random.Generator) -> list[float]:
    """The steel pipe rack with its pipe bundles; returns the level heights."""
    X, Y, Z = preset.size
    nbx, nby = preset.bays
    bay_x = min(6.0, (X - 2) / nbx)
    bay_y = min(3.5, (Y * 0.3) / nby)
    x0 = (X - nbx * bay_x) / 2
    y0 = Y * 0.3
    levels = [3.0 + 2.6 * k for k in range(preset.levels) if 3.0 + 2.6 * k < Z - 1.0]
    if not levels:
        return []
    top = levels[-1]
    xs = [x0 + i * bay_x for i in range(nbx + 1)]
    ys = [y0 + j * bay_y for j in range(nby + 1)]
    for x in xs:
        for y in ys:
            _ibeam(lay, (x, y, 0.0), (x, y, top + 0.2), depth=0.3, width=0.2, up=(1, 0, 0))
            occ.mark_box((x - 0.2, y - 0.2, 0), (x + 0.2, y + 0.2, top + 0.3))
    for z in levels:
        for y in ys:
            _ibeam(lay, (xs[0] - 0.3, y, z), (xs[-1] + 0.3, y, z), depth=0.3, width=0.15)
        for x in xs:
            _ibeam(lay, (x, ys[0] - 0.3, z), (x, ys[-1] + 0.3, z), depth=0.25, width=0.15)
        occ.mark_box((xs[0] - 0.3, ys[0] - 0.3, z - 0.2), (xs[-1] + 0.3, ys[-1] + 0.3, z + 0.2))
    # a walkway platform along one edge of the first level, with stairs up to it
    z1 = levels[0]
    lay.table.aabox((xs[0], ys[0] - 1.2, z1 + 0.15), (xs[-1], ys[0] - 0.2, z1 + 0.2), semantic="platform")
    lay.distractor("platform", lo=(xs[0], ys[0] - 1.2, z1 + 0.15), hi=(xs[-1], ys[0] - 0.2, z1 + 0.2))
    occ.mark_box((xs[0], ys[0] - 1.2, z1 + 0.1), (xs[-1], ys[0] - 0.2, z1 + 0.25))
    steps = int(z1 / 0.2)
    sx = xs[0] + 0.3 + 0.25 * steps          # the stairs climb towards -x under the platform's start
    sx = min(sx, xs[-1] - 0.3)
    tread = min(0.25, (sx - 0.3) / steps)
    for k in range(steps):
        lo = (sx - tread * (k + 1), ys[0] - 2.2, 0.2 * k)
        hi = (sx - tread * k, ys[0] - 1.3, 0.2 * k + 0.05)
        lay.table.aabox(lo, hi, semantic="stairs")
    lay.distractor("stairs", lo=(sx - tread * steps, ys[0] - 2.2, 0.0), hi=(sx, ys[0] - 1.3, z1), steps=steps)
    occ.mark_box((sx - tread * steps, ys[0] - 2.2, 0.0), (sx, ys[0] - 1.3, z1))
    # bundles of parallel pipes on every level, some split by flanges; at most a third of the truth,
    # so the free runs (with their vertical and oblique legs) are not crowded out
    budget = max(4, preset.cylinders // 3)
    for z in levels:
        y = ys[0] + 0.3
        while y < ys[-1] - 0.3 and len(lay.cylinders) < budget:
            r = _pick_radius(rng, 0.3)
            yc = y + r
            if yc + r > ys[-1] - 0.2:
                break
            zc = z + 0.15 + r + 0.01
            xa, xb = xs[0] - rng.uniform(0.2, 1.5), xs[-1] + rng.uniform(0.2, 1.5)
            xa, xb = max(0.3, xa), min(X - 0.3, xb)
            cuts = [xa]
            if rng.random() < 0.4:
                cuts.append(float(rng.uniform(xa + 1.0, xb - 1.0)))
            cuts.append(xb)
            for k in range(len(cuts) - 1):
                fl = 0.0
                if k > 0:
                    fl = _flange(lay, np.array([cuts[k], yc, zc]), np.array([1.0, 0, 0]), r) / 2
                a_ = cuts[k] + fl
                b_ = cuts[k + 1] - (_flange_half(r) if k + 1 < len(cuts) - 1 else 0.0)
                lay.truth_tube((a_, yc, zc), (b_, yc, zc), r, "pipe", rng, perforate=0.1)
            occ.mark_capsule((xa, yc, zc), (xb, yc, zc), r + 0.03)
            y = yc + r + rng.uniform(0.08, 0.35)
    return levels


def _flange_half(radius: float) -> float:
    return max(0.04, 0.5 * radius) / 2


def _equipment(lay: Layout, occ: Occupancy, preset: ScenePreset, rng: np.random.Generator) -> list[tuple]:
    """Vessels, columns, drums, spherical tanks and pumps; returns nozzles ``(point, direction, r_max)``."""
    X, Y, Z = preset.size
    nozzles: list[tuple] = []

    def place(rx: float, ry: float, height: float, tries: int = 60):
        for _ in range(tries):
            cx, cy = rng.uniform(rx + 0.5, X - rx - 0.5), rng.uniform(ry + 0.5, Y - ry - 0.5)
            lo, hi = (cx - rx - 0.3, cy - ry - 0.3, 0.0), (cx + rx + 0.3, cy + ry + 0.3, height + 0.3)
            if occ.box_free(lo, hi):
                occ.mark_box(lo, hi)
                return cx, cy
        return None

    for k in range(preset.vessels):
        column = k % 3 == 2
        r = float(rng.uniform(0.35, 0.9) if column else rng.uniform(0.5, min(2.0, X / 8)))
        h = float(rng.uniform(0.6, 0.9) * (Z - 1) if column else rng.uniform(2.5, min(Z - 1.5, 8.0)))
        at = place(r, r, h + r)
        if at is None:
            continue
        cx, cy = at
        lay.truth_tube((cx, cy, 0.0), (cx, cy, h), r, "column" if column else "vessel", rng, perforate=0.05)
        lay.table.sphere((cx, cy, h), r, semantic="cap")   # a hemispherical head (its lower half is hidden)
        lay.distractor("head", centre=(cx, cy, h), radius=r)
        for _ in range(int(rng.integers(1, 4))):
            ang = rng.uniform(0, 2 * np.pi)
            d = np.array([math.cos(ang), math.sin(ang), 0.0])
            z = rng.uniform(0.6, h - 0.4)
            nozzles.append((np.array([cx, cy, z]) + d * r, d, 0.3 * r))
    for _ in range(preset.drums):
        r = float(rng.uniform(0.4, 1.1))
        length = float(rng.uniform(2.0, min(6.0, X / 3)))
        along_x = rng.random() < 0.5
        rx, ry = (length / 2 + r, r) if along_x else (r, length / 2 + r)
        at = place(rx, ry, 2 * r + 0.8)
        if at is None:
            continue
        cx, cy = at
        zc = r + 0.6
        d = np.array([1.0, 0, 0]) if along_x else np.array([0, 1.0, 0])
        c = np.array([cx, cy, zc])
        lay.truth_tube(c - d * length / 2, c + d * length / 2, r, "tank", rng, perforate=0.05)
        for end in (c - d * length / 2, c + d * length / 2):
            lay.table.sphere(end, r, semantic="cap")
            lay.distractor("head", centre=end, radius=r)
        for s in (-0.3, 0.3):
            sc = c + d * s * length
            half = np.where(d > 0, 0.15, r * 0.8)
            lay.table.aabox((sc[0] - half[0], sc[1] - half[1], 0.0), (sc[0] + half[0], sc[1] + half[1], zc - r * 0.5),
                            semantic="support")
        lay.distractor("saddles", centre=c, axis=d, length=length)
        nozzles.append((c + np.array([0, 0, r]), np.array([0, 0, 1.0]), 0.3 * r))
    for _ in range(preset.spheres):
        r = float(rng.uniform(0.8, min(2.2, Z / 4)))
        at = place(r, r, 2 * r + 1.0)
        if at is None:
            continue
        cx, cy = at
        lay.table.sphere((cx, cy, r + 1.0), r, semantic="sphere")
        for ang in np.arange(4) * np.pi / 2 + np.pi / 4:
            leg = np.array([cx + r * 0.8 * math.cos(ang), cy + r * 0.8 * math.sin(ang)])
            lay.table.aabox((leg[0] - 0.1, leg[1] - 0.1, 0), (leg[0] + 0.1, leg[1] + 0.1, r + 1.0), semantic="support")
        lay.distractor("sphere_tank", centre=(cx, cy, r + 1.0), radius=r)
    for _ in range(preset.pumps):
        sx, sy, sz = rng.uniform([0.4, 0.3, 0.4], [1.2, 0.8, 1.0])
        at = place(sx, sy, sz + 0.3)
        if at is None:
            continue
        cx, cy = at
        lay.table.aabox((cx - sx / 2, cy - sy / 2, 0), (cx + sx / 2, cy + sy / 2, sz), semantic="equipment")
        lay.table.aabox((cx + sx / 2, cy - sy / 4, 0.1), (cx + sx / 2 + 0.4, cy + sy / 4, sz * 0.7),
                        semantic="equipment")
        lay.distractor("pump", lo=(cx - sx / 2, cy - sy / 2, 0), hi=(cx + sx / 2 + 0.4, cy + sy / 2, sz))
        nozzles.append((np.array([cx, cy, sz]), np.array([0, 0, 1.0]), 0.1))
    return nozzles


def _run(lay: Layout, occ: Occupancy, rng: np.random.Generator, start, direction, radius: float,
         branches: list, *, budget: int) -> int:
    """Walk one pipe run from ``start``; returns the truth segments it added."""
    X, Y, Z = lay.size
    made = 0
    p = np.asarray(start, float)
    d = np.asarray(direction, float)
    r = radius
    seg_start = p.copy()
    n_seg = int(rng.integers(2, 7))
    for s in range(n_seg):
        if made >= budget:
            break
        bend = max(1.5 * r, 0.05)
        extent = min(7.0, max(X, Y, Z))
        length = float(rng.uniform(max(0.6, 8 * r), extent))
        ok = False
        for _ in range(4):
            end = p + d * length
            if occ.inside(end, r + 0.1) and occ.capsule_free(seg_start + d * (r + 0.05), end, r + 0.03):
                ok = True
                break
            length *= 0.55
            if length < max(0.5, 6 * r):
                break
        if not ok:
            break
        # the next direction: a right-angle turn, sometimes 45 degrees (oblique runs)
        perp = _perpendicular_dirs(d) if np.count_nonzero(np.abs(d) > 1e-9) == 1 else None
        if perp is None or len(perp) == 0 or rng.random() < 0.12:
            e1, e2, _ = orthonormal_frame(d)
            turn = e1 if rng.random() < 0.5 else e2
            nd = d + turn if rng.random() < 0.5 else turn
        else:
            vertical = [a for a in perp if abs(a[2]) > 0.5]
            if vertical and rng.random() < 0.6:     # plants rise and fall: prefer vertical legs
                nd = vertical[rng.integers(len(vertical))]
            else:
                nd = perp[rng.integers(len(perp))]
            if rng.random() < 0.1:
                nd = d + nd  # a 45-degree turn into an oblique run
        nd = nd / np.linalg.norm(nd)
        last = s == n_seg - 1
        theta = math.acos(float(np.clip(d @ nd, -1, 1)))
        tan_len = bend * math.tan(theta / 2)
        straight_end = end if last else end - d * tan_len
        if np.linalg.norm(straight_end - seg_start) < 0.3:
            break
        # a reducer at the start of some segments: the next size down
        a0 = seg_start
        if s > 0 and rng.random() < 0.1:
            smaller = PIPE_RADII[PIPE_RADII < r - 1e-9]
            if len(smaller):
                r2 = float(smaller[-1])
                cone_len = max(0.06, 2 * (r - r2))
                if np.linalg.norm(straight_end - seg_start) > cone_len + 0.4:
                    lay.table.cone(seg_start, seg_start + d * cone_len, r, r2)
                    lay.distractor("reducer", p0=seg_start, p1=seg_start + d * cone_len, r0=r, r1=r2)
                    a0 = seg_start + d * cone_len
                    r = r2
        # a flange pair splitting the straight part
        pieces = [a0, straight_end]
        seg_len = float(np.linalg.norm(straight_end - a0))
        if seg_len > 1.5 and rng.random() < 0.25:
            mid = a0 + d * seg_len * rng.uniform(0.3, 0.7)
            half = _flange(lay, mid, d, r) / 2
            pieces = [a0, mid - d * half, mid + d * half, straight_end]
        for q0, q1 in zip(pieces[0::2], pieces[1::2]):
            if made < budget:
                lay.truth_tube(q0, q1, r, "pipe", rng, perforate=0.12)
            else:
                # the far side of a flange pair the budget ran out at: still a straight pipe, so still
                # truth (every straight cylinder is), without holes and without a random draw, so the
                # rest of the scene stays what the same seed made before
                lay.truth_tube(q0, q1, r, "pipe", None)
            made += 1
        occ.mark_capsule(seg_start, end, r + 0.03)
        # a tee branching off
        if seg_len > 1.2 and rng.random() < 0.2:
            at = a0 + d * seg_len * rng.uniform(0.25, 0.75)
            bdirs = _perpendicular_dirs(d) if len(_perpendicular_dirs(d)) else [orthonormal_frame(d)[0]]
            bd = np.asarray(bdirs[rng.integers(len(bdirs))], float)
            rb = float(rng.choice(PIPE_RADII[PIPE_RADII <= r + 1e-9]))
            collar = 1.1 * r + 0.005
            lay.table.tube(at - d * (rb + 0.02), at + d * (rb + 0.02), collar, semantic="tee")
            lay.table.tube(at, at + bd * (collar + 0.03), rb * 1.1 + 0.004, semantic="tee")
            lay.distractor("tee", centre=at, main_axis=d, branch_axis=bd, radius=r, branch_radius=rb)
            branches.append((at + bd * (collar + 0.03), bd, rb))
        if last:
            if rng.random() < 0.5:
                lay.table.disc(end, d, r + 0.01, semantic="cap")
                lay.distractor("blind", centre=end, axis=d, radius=r)
            break
        elbow_in, elbow_out = _elbow(lay, end, d, nd, r, bend)
        occ.mark_capsule(elbow_in, elbow_out, r + bend * 0.3)
        seg_start = elbow_out
        p = elbow_out
        d = nd
    return made


def _pipes(lay: Layout, occ: Occupancy, preset: ScenePreset, nozzles: list, rng: np.random.Generator) -> None:
    X, Y, Z = preset.size
    branches: list = []
    attempts = 0
    queue = list(nozzles)
    while len(lay.cylinders) < preset.cylinders and attempts < preset.cylinders * 12:
        attempts += 1
        budget = preset.cylinders - len(lay.cylinders)
        if branches:
            start, d, r = branches.pop()
        elif queue:
            start, d, rmax = queue.pop(0)
            r = _pick_radius(rng, max(0.02, min(0.3, rmax)))
            start = start + d * 0.05
        else:
            r = _pick_radius(rng)
            start = rng.uniform([r + 0.5, r + 0.5, r + 0.3], [X - r - 0.5, Y - r - 0.5, Z - r - 0.5])
            weights = np.array([1, 1, 1, 1, 2.5, 1.0])
            d = _AXES[rng.choice(6, p=weights / weights.sum())]
            if rng.random() < 0.1:
                d = d + _perpendicular_dirs(d)[rng.integers(4)]
                d = d / np.linalg.norm(d)
            if not occ.capsule_free(start, start + d * 0.3, r + 0.05):
                continue
        _run(lay, occ, rng, start, d, r, branches, budget=budget)


def _clutter(lay: Layout, occ: Occupancy, preset: ScenePreset, rng: np.random.Generator) -> None:
    X, Y, Z = preset.size
    for _ in range(max(2, preset.cylinders // 15)):          # cable trays: long thin strips
        z = rng.uniform(2.0, Z - 1.0)
        if rng.random() < 0.5:
            y, x0 = rng.uniform(0.5, Y - 0.5), rng.uniform(0.3, X / 2)
            lo, hi = (x0, y, z), (min(X - 0.3, x0 + rng.uniform(2, X / 2)), y + 0.3, z + 0.08)
        else:
            x, y0 = rng.uniform(0.5, X - 0.5), rng.uniform(0.3, Y / 2)
            lo, hi = (x, y0, z), (x + 0.3, min(Y - 0.3, y0 + rng.uniform(2, Y / 2)), z + 0.08)
        if occ.box_free(lo, hi):
            lay.table.aabox(lo, hi, semantic="clutter")
            lay.distractor("cable_tray", lo=lo, hi=hi)
            occ.mark_box(lo, hi)
    for _ in range(max(4, preset.cylinders // 6)):           # boxes and balls lying about
        c = rng.uniform([0.3, 0.3, 0.0], [X - 0.3, Y - 0.3, 0.0])
        if rng.random() < 0.7:
            s = rng.uniform([0.1, 0.1, 0.1], [0.8, 0.8, 1.2])
            lo, hi = (c[0], c[1], 0.0), (c[0] + s[0], c[1] + s[1], s[2])
            if occ.box_free(lo, hi):
                lay.table.aabox(lo, hi, semantic="clutter")
                lay.distractor("box", lo=lo, hi=hi)
                occ.mark_box(lo, hi)
        else:
            r = rng.uniform(0.05, 0.4)
            lo, hi = (c[0] - r, c[1] - r, 0.0), (c[0] + r, c[1] + r, 2 * r)
            if occ.box_free(lo, hi):
                lay.table.sphere((c[0], c[1], r), r, semantic="clutter")
                lay.distractor("ball", centre=(c[0], c[1], r), radius=r)
                occ.mark_box(lo, hi)


def _stations(lay: Layout, occ: Occupancy, preset: ScenePreset, levels: list[float],
              rng: np.random.Generator) -> None:
    X, Y, Z = preset.size
    cands = rng.uniform([0.5, 0.5], [X - 0.5, Y - 0.5], (400, 2))
    free = [np.array([x, y, 1.6]) for x, y in cands
            if occ.box_free((x - 0.35, y - 0.35, 0.0), (x + 0.35, y + 0.35, 2.2))]
    if not free:
        free = [np.array([0.3, 0.3, 1.6])]
    chosen = [free[0]]
    while len(chosen) < min(preset.stations, len(free)):     # farthest-point spread
        dist = np.min([[np.linalg.norm(f[:2] - c[:2]) for c in chosen] for f in free], axis=1)
        chosen.append(free[int(np.argmax(dist))])
    if levels and preset.stations >= 4:                      # one up on the platform
        # the walkway platform runs along y = 0.3 Y - 0.7 at the first level (see _rack)
        lay.stations.append(np.array([X / 2, Y * 0.3 - 0.7, levels[0] + 0.2 + 1.6]))
        chosen = chosen[: preset.stations - 1]
    lay.stations = chosen + lay.stations


def lay_out(preset: ScenePreset, *, seed: int) -> Layout:
    """Lay out a plant of ``preset``, deterministically from ``seed``.

    Returns
    -------
    Layout
    """
    rng = np.random.default_rng(seed)
    lay = Layout(size=np.asarray(preset.size, float))
    cell = 0.1 if max(preset.size) < 20 else 0.15
    occ = Occupancy((0, 0, 0), preset.size, cell=cell)
    _floor_and_wall(lay, preset.size)
    levels = _rack(lay, occ, preset, rng)
    nozzles = _equipment(lay, occ, preset, rng)
    _pipes(lay, occ, preset, nozzles, rng)
    _clutter(lay, occ, preset, rng)
    _stations(lay, occ, preset, levels, rng)
    return lay
