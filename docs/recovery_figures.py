"""The cross-section of one track's points with the cylinders fitted from its two starts, for the
README: a variant track's points seen along its fitted axis, the circle it was started from and
fitted to with the old start (half its widest box at the points' centroid) and with the circle its
points make seen along the strip (``RecoveryParams.variant_circle_start``), and the truth.

    .venv/bin/python docs/recovery_figures.py OUT CLOUD --track 21 [--truth scene.json --truth-id 31]

``OUT`` is a ``slicetrack detect`` output folder (its ``seq-z/results/`` and ``points.npz``), ``CLOUD``
the cloud it was detected on. Writes ``docs/recovery_strip_circle.png``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

DOCS = Path(__file__).resolve().parent


def result_track(seq: Path, track_id: int):
    """The tracker's track ``track_id`` of sequence folder ``seq``, rebuilt from ``results/``."""
    from slicetrack.datasets import sidecars
    from slicetrack.datasets.sequence import SequenceFolder
    from slicetrack.detection.mdp import Track

    folder = SequenceFolder(seq)
    table = folder.read_results()
    rows = np.flatnonzero(np.asarray(table.ids) == track_id)
    if not len(rows):
        raise SystemExit(f"{seq}: no track {track_id} in results/tracks.txt")
    rows = rows[np.argsort(np.asarray(table.frame)[rows], kind="stable")]
    frames = np.asarray(table.frame)[rows].astype(np.int64)
    info = {r.id: r for r in sidecars.read_result_tracks(seq / "results" / "tracks.csv")}
    states = {(f, i): s for f, i, s in sidecars.read_states(seq / "results" / "states.csv")}
    online = np.array([states.get((int(f), track_id)) == "Online" for f in frames])
    return Track(track_id, info[track_id].orientation == "variant", frames, np.asarray(table.boxes)[rows].astype(float),
                 table.column("conf")[rows].astype(float), online, None)


def detection_points(out: Path, cloud_path: Path):
    """``(seq, mapping, cloud, frame_points)`` of a detection output folder's z sequence and the cloud
    it was detected on: what the recovery reads."""
    from slicetrack.datasets.clouds import open_cloud
    from slicetrack.datasets.sequence import SequenceFolder
    from slicetrack.detection.track_fit import FramePoints
    from slicetrack.slicing.mapping import SliceMapping

    seq = out / "seq-z"
    folder = SequenceFolder(seq)
    mapping = SliceMapping.from_json(folder.slices_json())
    offsets, indices = folder.point_index()
    cloud = open_cloud(cloud_path).read_xyz()
    return seq, mapping, cloud, FramePoints(cloud.xyz, mapping, offsets, indices)


def main() -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from slicetrack.detection.recovered import RecoveryParams
    from slicetrack.detection.track_fit import _initial, fit_points, track_points
    from slicetrack.geometry.sampling import orthonormal_frame

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("cloud", type=Path)
    ap.add_argument("--track", type=int, required=True)
    ap.add_argument("--truth", type=Path, default=None, help="the scene's scene.json")
    ap.add_argument("--truth-id", type=int, default=None)
    ap.add_argument("--png", type=Path, default=DOCS / "recovery_strip_circle.png")
    args = ap.parse_args()

    seq, mapping, cloud, fp = detection_points(args.out, args.cloud)
    track = result_track(seq, args.track)
    new = RecoveryParams()
    old = replace(new, variant_circle_start=False)
    idx = track_points(track, fp, margin=new.margin)
    pts = np.asarray(cloud.xyz[idx], dtype=np.float64)
    fits = {}
    for name, rp in (("old start", old), ("circle start", new)):
        axis, centre, radius = _initial(track, pts, mapping, rp)
        rec = fit_points(idx, cloud.xyz, (("z", track.id),), track.orientation, 1.0, rp, axis=axis, centre=centre,
                         radius=radius)
        fits[name] = (centre, radius, rec.fit)
    ref = fits["circle start"][2]
    a = ref.axis
    u, v, _ = orthonormal_frame(a)
    if abs(v @ mapping.axis) < abs(u @ mapping.axis):
        u, v = v, u
    if v @ mapping.axis < 0:
        v = -v
    if u @ np.cross(a, v) < 0:
        u = -u

    def across(p: np.ndarray) -> np.ndarray:
        q = np.atleast_2d(p) - ref.p0
        return np.c_[q @ u, q @ v]

    fig, ax = plt.subplots(figsize=(8, 7))
    xy = across(pts)
    rng = np.random.default_rng(0)
    show = rng.choice(len(xy), min(len(xy), 40_000), replace=False)
    ax.scatter(xy[show, 0], xy[show, 1], s=0.3, c="0.55", label=f"track {track.id}'s points ({len(pts):,})")
    t = np.linspace(0, 2 * np.pi, 400)
    colours = {"old start": "tab:red", "circle start": "tab:green"}
    for name, (centre, radius, fit) in fits.items():
        c = across(centre)[0]
        ax.plot(c[0] + radius * np.cos(t), c[1] + radius * np.sin(t), ls=":", lw=1.2, c=colours[name],
                label=f"{name}: r {radius:.3f} m")
        if fit is not None and fit.ok:
            f = across(fit.p0)[0]
            ax.plot(f[0] + fit.radius * np.cos(t), f[1] + fit.radius * np.sin(t), lw=1.8, c=colours[name],
                    label=f"fitted from it: r {fit.radius:.3f} m, {fit.n_inliers:,} inliers")
    if args.truth is not None and args.truth_id is not None:
        doc = json.loads(args.truth.read_text(encoding="utf-8"))
        cyl = next(c for c in doc["cylinders"] if c["id"] == args.truth_id)
        c = across(np.asarray(cyl["p0"], float) - cloud.origin)[0]
        r = float(cyl["radius"])
        ax.plot(c[0] + r * np.cos(t), c[1] + r * np.sin(t), lw=1.0, ls="--", c="k",
                label=f"truth {cyl['id']}: r {r:.3f} m")
    d = np.asarray(mapping.axis, float)
    for k in np.unique(track.frames):                  # the slices' planes, through the slabs the points come from
        h = (float(mapping.frame_c(int(k))) - ref.p0 @ d) * (v @ d)
        ax.axhline(h, c="0.85", lw=0.5, zorder=0)
    ax.set_aspect("equal")
    ax.set_xlabel("across the axis, in the slice plane (m)")
    ax.set_ylabel("along the slicing axis (m)")
    where = f"{args.out.resolve().parent.name}/{args.out.name}"
    ax.set_title(f"{where}: track {track.id} ({track.orientation}, frames {track.frames[0]}-{track.frames[-1]}) "
                 "seen along its axis", fontsize=10)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(args.png, dpi=120)
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
