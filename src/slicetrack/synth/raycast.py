"""A terrestrial laser scanner simulated by casting its ray grid against the solids of a scene.

Each station sweeps azimuth x elevation at a fixed angular step; each ray returns the nearest
surface it meets, so occlusion (by other solids and by a solid's own far side), density falling
with distance and the scan pattern come out of the geometry, not out of rules. Rays are traced
through a uniform grid of cells listing the solids whose bounds touch them (3D DDA), in compiled,
parallel code. Angles are jittered by a hash of the ray's index, so a seed gives the same points
whatever the thread count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from slicetrack.synth.primitives import BOX, CONE, DISC, SPHERE, TUBE

__all__ = ["SceneGrid", "build_grid", "cast_station_band", "station_rays"]


@dataclass(frozen=True)
class SceneGrid:
    """The packed scene and its acceleration grid.

    Attributes
    ----------
    kind, params, holes :
        As :meth:`PrimitiveTable.arrays`.
    lo : (3,) float64
        Grid corner.
    cell : float
        Cell size, metres.
    dims : (3,) int64
    cell_start : (nx*ny*nz + 1,) int64
    cell_items : (m,) int32
        CSR of the solids overlapping each cell.
    """

    kind: np.ndarray
    params: np.ndarray
    holes: np.ndarray
    lo: np.ndarray
    cell: float
    dims: np.ndarray
    cell_start: np.ndarray
    cell_items: np.ndarray


def build_grid(arrays: dict[str, np.ndarray], aabbs: np.ndarray, *, cell: float = 0.5) -> SceneGrid:
    """Bin every solid into the cells its bounds overlap.

    Parameters
    ----------
    arrays : dict
        :meth:`PrimitiveTable.arrays`.
    aabbs : (n, 6) float64
        Bounds of each solid.
    cell : float
        Cell size in metres: about the size of a typical solid.
    """
    lo = aabbs[:, :3].min(axis=0) - 1e-3
    hi = aabbs[:, 3:].max(axis=0) + 1e-3
    dims = np.maximum(1, np.ceil((hi - lo) / cell).astype(np.int64))
    c0 = np.clip(np.floor((aabbs[:, :3] - lo) / cell).astype(np.int64), 0, dims - 1)
    c1 = np.clip(np.floor((aabbs[:, 3:] - lo) / cell).astype(np.int64), 0, dims - 1)
    counts = np.zeros(int(np.prod(dims)), dtype=np.int64)
    pairs_cell, pairs_item = [], []
    for k in range(len(aabbs)):
        ix, iy, iz = (np.arange(c0[k, j], c1[k, j] + 1) for j in range(3))
        cells = ((ix[:, None, None] * dims[1] + iy[None, :, None]) * dims[2] + iz[None, None, :]).ravel()
        pairs_cell.append(cells)
        pairs_item.append(np.full(len(cells), k, dtype=np.int32))
    cells = np.concatenate(pairs_cell)
    items = np.concatenate(pairs_item)
    order = np.argsort(cells, kind="stable")
    np.add.at(counts, cells, 1)
    start = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    return SceneGrid(arrays["kind"], arrays["params"], arrays["holes"], lo, float(cell), dims, start,
                     items[order])


# ---------------------------------------------------------------------- intersections
@numba.njit(inline="always")
def _in_hole(holes, first, count, t, s, circumference):  # pragma: no cover - compiled
    for h in range(first, first + count):
        dt = (t - holes[h, 0]) / holes[h, 2]
        ds = s - holes[h, 1]
        # the arc distance wraps around the circumference
        if ds > circumference / 2:
            ds -= circumference
        elif ds < -circumference / 2:
            ds += circumference
        ds /= holes[h, 3]
        if dt * dt + ds * ds <= 1.0:
            return True
    return False


@numba.njit(cache=True)
def _hit_tube(p, holes, ox, oy, oz, dx, dy, dz, tmax):  # pragma: no cover - compiled
    wx, wy, wz = p[3], p[4], p[5]
    qx, qy, qz = ox - p[0], oy - p[1], oz - p[2]
    qw = qx * wx + qy * wy + qz * wz
    dw = dx * wx + dy * wy + dz * wz
    # components perpendicular to the axis
    qpx, qpy, qpz = qx - qw * wx, qy - qw * wy, qz - qw * wz
    dpx, dpy, dpz = dx - dw * wx, dy - dw * wy, dz - dw * wz
    a = dpx * dpx + dpy * dpy + dpz * dpz
    if a < 1e-14:
        return -1.0
    r = p[10]
    b = 2.0 * (qpx * dpx + qpy * dpy + qpz * dpz)
    c = qpx * qpx + qpy * qpy + qpz * qpz - r * r
    disc = b * b - 4 * a * c
    if disc < 0:
        return -1.0
    sq = math.sqrt(disc)
    n_holes = int(p[12])
    for t in ((-b - sq) / (2 * a), (-b + sq) / (2 * a)):
        if t <= 1e-6 or t >= tmax:
            continue
        h = qw + t * dw
        if h < 0 or h > p[9]:
            continue
        if n_holes > 0:
            hx, hy, hz = qpx + t * dpx, qpy + t * dpy, qpz + t * dpz
            e1x, e1y, e1z = p[6], p[7], p[8]
            e2x, e2y, e2z = wy * e1z - wz * e1y, wz * e1x - wx * e1z, wx * e1y - wy * e1x
            phi = math.atan2(hx * e2x + hy * e2y + hz * e2z, hx * e1x + hy * e1y + hz * e1z)
            if phi < 0:
                phi += 2 * math.pi
            if _in_hole(holes, int(p[11]), n_holes, h, phi * r, 2 * math.pi * r):
                continue
        return t
    return -1.0


@numba.njit(cache=True)
def _hit_cone(p, ox, oy, oz, dx, dy, dz, tmax):  # pragma: no cover - compiled
    wx, wy, wz = p[3], p[4], p[5]
    length, r0, r1 = p[6], p[7], p[8]
    k = (r1 - r0) / length
    qx, qy, qz = ox - p[0], oy - p[1], oz - p[2]
    qw = qx * wx + qy * wy + qz * wz
    dw = dx * wx + dy * wy + dz * wz
    qq = qx * qx + qy * qy + qz * qz
    qd = qx * dx + qy * dy + qz * dz
    # |q + t d|^2 - h^2 - (r0 + k h)^2 = 0 with h = qw + t dw
    a = 1.0 - dw * dw - k * k * dw * dw
    b = 2.0 * (qd - qw * dw - k * dw * (r0 + k * qw))
    c = qq - qw * qw - (r0 + k * qw) ** 2
    if abs(a) < 1e-14:
        if abs(b) < 1e-14:
            return -1.0
        roots = (-c / b, -1.0)
    else:
        disc = b * b - 4 * a * c
        if disc < 0:
            return -1.0
        sq = math.sqrt(disc)
        t1, t2 = (-b - sq) / (2 * a), (-b + sq) / (2 * a)
        roots = (min(t1, t2), max(t1, t2))
    for t in roots:
        if t <= 1e-6 or t >= tmax:
            continue
        h = qw + t * dw
        if 0 <= h <= length and r0 + k * h >= 0:
            return t
    return -1.0


@numba.njit(cache=True)
def _hit_disc(p, ox, oy, oz, dx, dy, dz, tmax):  # pragma: no cover - compiled
    nx, ny, nz = p[3], p[4], p[5]
    den = dx * nx + dy * ny + dz * nz
    if abs(den) < 1e-12:
        return -1.0
    t = ((p[0] - ox) * nx + (p[1] - oy) * ny + (p[2] - oz) * nz) / den
    if t <= 1e-6 or t >= tmax:
        return -1.0
    hx, hy, hz = ox + t * dx - p[0], oy + t * dy - p[1], oz + t * dz - p[2]
    rr = hx * hx + hy * hy + hz * hz
    if rr > p[7] * p[7] or rr < p[6] * p[6]:
        return -1.0
    return t


@numba.njit(cache=True)
def _hit_box(p, ox, oy, oz, dx, dy, dz, tmax):  # pragma: no cover - compiled
    qx, qy, qz = ox - p[0], oy - p[1], oz - p[2]
    t0, t1 = -1e300, 1e300
    for j in range(3):
        ax, ay, az = p[6 + 3 * j], p[7 + 3 * j], p[8 + 3 * j]
        o = qx * ax + qy * ay + qz * az
        d = dx * ax + dy * ay + dz * az
        h = p[3 + j]
        if abs(d) < 1e-14:
            if abs(o) > h:
                return -1.0
            continue
        ta, tb = (-h - o) / d, (h - o) / d
        if ta > tb:
            ta, tb = tb, ta
        t0 = max(t0, ta)
        t1 = min(t1, tb)
        if t0 > t1:
            return -1.0
    if t0 > 1e-6 and t0 < tmax:
        return t0
    if t0 <= 1e-6 and t1 > 1e-6 and t1 < tmax:  # the ray starts inside: its exit
        return t1
    return -1.0


@numba.njit(cache=True)
def _hit_sphere(p, ox, oy, oz, dx, dy, dz, tmax):  # pragma: no cover - compiled
    qx, qy, qz = ox - p[0], oy - p[1], oz - p[2]
    b = qx * dx + qy * dy + qz * dz
    c = qx * qx + qy * qy + qz * qz - p[3] * p[3]
    disc = b * b - c
    if disc < 0:
        return -1.0
    sq = math.sqrt(disc)
    for t in (-b - sq, -b + sq):
        if 1e-6 < t < tmax:
            return t
    return -1.0


@numba.njit(cache=True)
def _hit(kind, p, holes, ox, oy, oz, dx, dy, dz, tmax):  # pragma: no cover - compiled
    if kind == TUBE:
        return _hit_tube(p, holes, ox, oy, oz, dx, dy, dz, tmax)
    if kind == DISC:
        return _hit_disc(p, ox, oy, oz, dx, dy, dz, tmax)
    if kind == BOX:
        return _hit_box(p, ox, oy, oz, dx, dy, dz, tmax)
    if kind == SPHERE:
        return _hit_sphere(p, ox, oy, oz, dx, dy, dz, tmax)
    if kind == CONE:
        return _hit_cone(p, ox, oy, oz, dx, dy, dz, tmax)
    return -1.0


@numba.njit(cache=True)
def _trace(kinds, params, holes, lo, cell, dims, cstart, citems, ox, oy, oz, dx, dy, dz, max_range):
    # pragma: no cover - compiled
    nx, ny, nz = dims[0], dims[1], dims[2]
    hi_x, hi_y, hi_z = lo[0] + nx * cell, lo[1] + ny * cell, lo[2] + nz * cell
    # entry into the grid's box
    t_in, t_out = 0.0, max_range
    for o, d, a, b in ((ox, dx, lo[0], hi_x), (oy, dy, lo[1], hi_y), (oz, dz, lo[2], hi_z)):
        if abs(d) < 1e-14:
            if o < a or o > b:
                return -1.0, -1
            continue
        ta, tb = (a - o) / d, (b - o) / d
        if ta > tb:
            ta, tb = tb, ta
        t_in = max(t_in, ta)
        t_out = min(t_out, tb)
    if t_in > t_out:
        return -1.0, -1
    px, py, pz = ox + t_in * dx, oy + t_in * dy, oz + t_in * dz
    ix = min(max(int((px - lo[0]) / cell), 0), nx - 1)
    iy = min(max(int((py - lo[1]) / cell), 0), ny - 1)
    iz = min(max(int((pz - lo[2]) / cell), 0), nz - 1)
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    sz = 1 if dz > 0 else -1
    big = 1e300
    tdx = cell / abs(dx) if abs(dx) > 1e-14 else big
    tdy = cell / abs(dy) if abs(dy) > 1e-14 else big
    tdz = cell / abs(dz) if abs(dz) > 1e-14 else big
    nbx = lo[0] + (ix + (1 if sx > 0 else 0)) * cell
    nby = lo[1] + (iy + (1 if sy > 0 else 0)) * cell
    nbz = lo[2] + (iz + (1 if sz > 0 else 0)) * cell
    tmx = (nbx - ox) / dx if abs(dx) > 1e-14 else big
    tmy = (nby - oy) / dy if abs(dy) > 1e-14 else big
    tmz = (nbz - oz) / dz if abs(dz) > 1e-14 else big
    best_t, best_k = max_range, -1
    while True:
        c = (ix * ny + iy) * nz + iz
        for j in range(cstart[c], cstart[c + 1]):
            k = citems[j]
            t = _hit(kinds[k], params[k], holes, ox, oy, oz, dx, dy, dz, best_t)
            if t > 0 and t < best_t:
                best_t, best_k = t, k
        t_exit = min(tmx, min(tmy, tmz))
        if best_k >= 0 and best_t <= t_exit:
            return best_t, best_k
        if t_exit > t_out:
            break
        if tmx <= tmy and tmx <= tmz:
            ix += sx
            tmx += tdx
            if ix < 0 or ix >= nx:
                break
        elif tmy <= tmz:
            iy += sy
            tmy += tdy
            if iy < 0 or iy >= ny:
                break
        else:
            iz += sz
            tmz += tdz
            if iz < 0 or iz >= nz:
                break
    if best_k >= 0:
        return best_t, best_k
    return -1.0, -1


@numba.njit(inline="always")
def _hash01(x):  # pragma: no cover - compiled
    # splitmix64 finaliser -> uniform in [0, 1)
    z = (x + np.uint64(0x9E3779B97F4A7C15)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = ((z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = ((z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = z ^ (z >> np.uint64(31))
    return np.float64(z >> np.uint64(11)) / 9007199254740992.0


@numba.njit(parallel=True, cache=True)
def _cast_band(kinds, params, holes, lo, cell, dims, cstart, citems, station, step, el0, n_az, row0, row1,
               max_range, seed):  # pragma: no cover - compiled
    rows = row1 - row0
    n = rows * n_az
    t_out = np.empty(n, dtype=np.float64)
    k_out = np.empty(n, dtype=np.int32)
    d_out = np.empty((n, 3), dtype=np.float64)
    for q in numba.prange(n):
        r = row0 + q // n_az
        a = q % n_az
        key = np.uint64(seed) * np.uint64(1000003) + np.uint64(r) * np.uint64(n_az) + np.uint64(a)
        az = (a + _hash01(key * np.uint64(2))) * step
        el = el0 + (r + _hash01(key * np.uint64(2) + np.uint64(1))) * step
        ce = math.cos(el)
        dx, dy, dz = ce * math.cos(az), ce * math.sin(az), math.sin(el)
        t, k = _trace(kinds, params, holes, lo, cell, dims, cstart, citems, station[0], station[1], station[2],
                      dx, dy, dz, max_range)
        t_out[q] = t
        k_out[q] = k
        d_out[q, 0] = dx
        d_out[q, 1] = dy
        d_out[q, 2] = dz
    return t_out, k_out, d_out


def station_rays(step: float, *, el_min: float = -80.0, el_max: float = 85.0) -> tuple[int, int, float]:
    """The ray grid of a station at angular step ``step`` (radians).

    Returns
    -------
    n_az, n_el : int
        Azimuth and elevation counts.
    el0 : float
        Lowest elevation, radians.
    """
    n_az = int(round(2 * math.pi / step))
    el0 = math.radians(el_min)
    n_el = int(round((math.radians(el_max) - el0) / step))
    return n_az, n_el, el0


def cast_station_band(grid: SceneGrid, station: np.ndarray, *, step: float, rows: tuple[int, int],
                      max_range: float = 80.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Cast the rays of elevation rows ``rows[0]:rows[1]`` of one station.

    Parameters
    ----------
    grid : SceneGrid
    station : (3,) float64
        Scanner position.
    step : float
        Angular step, radians (the same in azimuth and elevation).
    rows : (int, int)
        Elevation rows to cast (a band, so memory stays bounded).
    max_range : float
        Returns farther than this are lost, metres.
    seed : int
        Jitter seed (one per station).

    Returns
    -------
    points : (m, 3) float64
        The returns, in scene coordinates.
    solid : (m,) int32
        Index of the solid each return lies on.
    """
    n_az, _, el0 = station_rays(step)
    station = np.asarray(station, dtype=np.float64)
    t, k, d = _cast_band(grid.kind, grid.params, grid.holes, grid.lo, grid.cell, grid.dims, grid.cell_start,
                         grid.cell_items, station, step, el0, n_az, rows[0], rows[1], max_range, seed)
    hit = k >= 0
    return station + t[hit, None] * d[hit], k[hit]
