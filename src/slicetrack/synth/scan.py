"""Scanning a laid-out plant into a point cloud with exact per-point truth, streamed to disk.

The ray step is chosen so the stations together return about the preset's point count times the
density multiplier; noise follows the contract (Gaussian, sigma = p/100 x the radius of the
cylinder a point lies on, x 0.1 m for other points); outliers are scattered through the volume.
Points go to ``cloud.ply`` band by band, so memory holds one band, never the cloud.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slicetrack.datasets.ply import PlyWriter
from slicetrack.errors import ParameterError
from slicetrack.synth.layout import Layout
from slicetrack.synth.primitives import SEMANTIC
from slicetrack.synth.raycast import build_grid, cast_station_band, station_rays

__all__ = ["ScanParams", "scan_layout"]

#: Rays per band: bounds the memory of one cast (about 60 bytes a ray).
BAND_RAYS = 2_000_000


@dataclass(frozen=True)
class ScanParams:
    """How the plant is scanned.

    Parameters
    ----------
    points : int
        Points wanted at density 1 (before outliers).
    density : float
        Multiplier of the point count (the paper's Table 5 rates: 0.5 ... 2), > 0.
    noise_percent : float
        Noise, 0 to 10 (% of the radius of the cylinder a point lies on, of 0.1 m elsewhere).
    outliers : float
        Fraction of extra points scattered uniformly through the volume, 0 to 0.2.
    max_range : float
        Scanner range, metres.
    """

    points: int
    density: float = 1.0
    noise_percent: float = 1.0
    outliers: float = 0.002
    max_range: float = 80.0

    def __post_init__(self) -> None:
        if not (self.density > 0 and math.isfinite(self.density)):
            raise ParameterError(f"density {self.density}: must be a positive number")
        if not 0 <= self.noise_percent <= 10:
            raise ParameterError(f"noise {self.noise_percent}: must be within 0..10 percent")
        if not 0 <= self.outliers <= 0.2:
            raise ParameterError(f"outliers {self.outliers}: must be within 0..0.2")
        if self.points < 1:
            raise ParameterError(f"points {self.points}: must be positive")


def _angular_step(grid, stations, target: int, max_range: float) -> float:
    """The ray step (radians) at which the stations return about ``target`` points."""
    coarse = math.radians(0.5)
    n_az, n_el, _ = station_rays(coarse)
    hits = sum(len(cast_station_band(grid, s, step=coarse, rows=(0, n_el), max_range=max_range, seed=9)[0])
               for s in stations)
    if hits == 0:
        raise ParameterError("no scanner ray hits the scene")
    return coarse * math.sqrt(hits / target)


def scan_layout(
    layout: Layout,
    path: str | Path,
    *,
    params: ScanParams,
    seed: int,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict:
    """Scan ``layout`` from its stations into the PLY file ``path``.

    The file has x, y, z (double when coordinates exceed 1e5, float otherwise), int ``instance``
    and uint8 ``semantic``.

    Parameters
    ----------
    layout : Layout
    path : str or Path
    params : ScanParams
    seed : int
        Noise, outliers and ray jitter follow from it.
    progress : callable, optional
        ``progress("scan", rays_done, rays_total)``.

    Returns
    -------
    dict
        Facts for ``scene.json``: points, angular step, per-station counts.
    """
    arrays = layout.table.arrays()
    grid = build_grid(arrays, layout.table.aabbs(), cell=0.5)
    stations = [np.asarray(s, float) for s in layout.stations]
    target = int(params.points * params.density)
    step = _angular_step(grid, stations, target, params.max_range)
    n_az, n_el, _ = station_rays(step)
    rows_per_band = max(1, BAND_RAYS // n_az)
    total_rays = len(stations) * n_az * n_el
    lo = np.zeros(3)
    hi = np.asarray(layout.size, float)
    sigma_of = params.noise_percent / 100.0 * np.where(
        np.isin(arrays["kind"], (0, 1, 4)), arrays["noise_radius"], 0.1)
    per_station = []
    done = 0
    with PlyWriter(path, extra={"instance": np.int32, "semantic": np.uint8}) as out:
        for si, station in enumerate(stations):
            count = 0
            for band, r0 in enumerate(range(0, n_el, rows_per_band)):
                r1 = min(n_el, r0 + rows_per_band)
                pts, solid = cast_station_band(grid, station, step=step, rows=(r0, r1),
                                               max_range=params.max_range, seed=seed * 7919 + si)
                rng = np.random.default_rng([seed, si, band])
                if params.noise_percent > 0 and len(pts):
                    pts = pts + rng.normal(size=pts.shape) * sigma_of[solid][:, None]
                inst = arrays["instance"][solid]
                sem = arrays["semantic"][solid]
                n_out = int(rng.binomial(len(pts), params.outliers)) if params.outliers else 0
                if n_out:
                    pts = np.concatenate([pts, rng.uniform(lo, hi, (n_out, 3))])
                    inst = np.concatenate([inst, np.zeros(n_out, np.int32)])
                    sem = np.concatenate([sem, np.full(n_out, SEMANTIC["outlier"], np.uint8)])
                out.write(pts, instance=inst, semantic=sem)
                count += len(pts)
                done += (r1 - r0) * n_az
                if progress:
                    progress("scan", done, total_rays)
            per_station.append(count)
    return {"points": int(sum(per_station)), "angular_step_deg": math.degrees(step),
            "station_points": per_station, "rays": total_rays}
