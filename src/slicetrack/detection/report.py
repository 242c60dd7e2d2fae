"""``report.png`` of a detection run: top and side views of the labelled cloud and the cylinders,
and the time each stage took (matplotlib, Agg: no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slicetrack.geometry.cylinders import Cylinder

__all__ = ["write_report"]

_MAX_POINTS = 200_000


def _palette(n: int) -> np.ndarray:
    """(n + 1, 3) colours: grey for unlabelled, then a repeating qualitative set."""
    import matplotlib

    base = np.array(matplotlib.colormaps["tab20"].colors)
    out = np.empty((n + 1, 3))
    out[0] = (0.78, 0.78, 0.78)
    if n:
        out[1:] = base[np.arange(n) % len(base)]
    return out


def write_report(path: str | Path, xyz: np.ndarray, origin: np.ndarray, labels: np.ndarray,
                 cylinders: list[Cylinder], timings: dict[str, float], *, title: str = "") -> Path:
    """Write the report figure.

    Parameters
    ----------
    path : str or Path
    xyz : (N, 3) float
        The cloud relative to ``origin``.
    origin : (3,) float64
    labels : (N,) int
        Cylinder id per point (0 = none).
    cylinders : list of Cylinder
        In input coordinates.
    timings : dict of str to float
        Seconds per stage (``total`` drawn as the title of the bar chart).
    title : str
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    n = len(xyz)
    rng = np.random.default_rng(0)
    pick = rng.choice(n, _MAX_POINTS, replace=False) if n > _MAX_POINTS else np.arange(n)
    pick = np.sort(pick)
    p = np.asarray(xyz[pick], dtype=np.float64)
    lab = np.asarray(labels)[pick]
    ids = {c.id: k + 1 for k, c in enumerate(cylinders)}
    col = _palette(len(cylinders))
    k = np.array([ids.get(int(v), 0) for v in lab]) if len(cylinders) else np.zeros(len(lab), int)
    org = np.asarray(origin, dtype=np.float64)
    fig = plt.figure(figsize=(16, 9), dpi=100)
    gs = fig.add_gridspec(2, 3, width_ratios=[1.25, 1.25, 0.8])
    views = [(fig.add_subplot(gs[:, 0]), (0, 1), "top view (x, y)"),
             (fig.add_subplot(gs[0, 1]), (0, 2), "side view (x, z)"),
             (fig.add_subplot(gs[1, 1]), (1, 2), "side view (y, z)")]
    bg = k == 0
    for ax, (i, j), name in views:
        ax.scatter(p[bg, i], p[bg, j], s=0.2, c=[col[0]], linewidths=0, rasterized=True)
        ax.scatter(p[~bg, i], p[~bg, j], s=0.6, c=col[k[~bg]], linewidths=0, rasterized=True)
        for c in cylinders:
            a, b = np.asarray(c.p0) - org, np.asarray(c.p1) - org
            ax.plot([a[i], b[i]], [a[j], b[j]], "-", color=col[ids[c.id]] * 0.6, lw=1.2)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("xyz"[i] + " (m, from the origin)", fontsize=8)
        ax.set_ylabel("xyz"[j] + " (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    ax = fig.add_subplot(gs[0, 2])
    stages = [(s, v) for s, v in timings.items() if s != "total"]
    ax.barh([s for s, _ in stages][::-1], [v for _, v in stages][::-1], color="#4c72b0")
    total = timings.get("total", sum(v for _, v in stages))
    ax.set_title(f"time per stage, total {total:.1f} s", fontsize=10)
    ax.set_xlabel("s", fontsize=8)
    ax.tick_params(labelsize=8)
    ax = fig.add_subplot(gs[1, 2])
    if cylinders:
        r = np.array([c.radius for c in cylinders])
        length = np.array([c.length for c in cylinders])
        var = np.array([c.orientation == "variant" for c in cylinders])
        ax.scatter(r[~var], length[~var], s=14, label="invariant", color="#4c72b0")
        ax.scatter(r[var], length[var], s=14, label="variant", color="#dd8452")
        ax.set_xscale("log")
        from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

        ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.legend(fontsize=8)
    ax.set_title(f"{len(cylinders)} cylinders: length against radius", fontsize=10)
    ax.set_xlabel("radius (m)", fontsize=8)
    ax.set_ylabel("length (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.suptitle(title or "slicetrack detect", fontsize=12)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
