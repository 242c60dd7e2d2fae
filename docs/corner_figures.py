"""Two tracks' fits seen along their axes with the two straight faces of the corner check, for the
README: a fit through the corner of an I-beam, which two lines explain better than its circle, and
a pipe's, which they explain worse (``detection.cylinder_checks.two_faces``, the check
``detection.misfits.reject_two_faces``).

    .venv/bin/python docs/corner_figures.py OUT CLOUD --tracks 52 123

``OUT`` is a ``slicetrack detect`` output folder (its ``seq-z/results/`` and ``points.npz``; the
benchmark's scenes keep theirs as ``detect-z``), ``CLOUD`` the cloud it was detected on. Writes
``docs/recovery_corner.png``; the README's picture is medium plant 29 at 3 % noise, tracks 52 and 123.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from recovery_figures import detection_points, result_track

DOCS = Path(__file__).resolve().parent


def main() -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from slicetrack.detection.cylinder_checks import two_faces
    from slicetrack.detection.recovered import RecoveryParams
    from slicetrack.detection.track_fit import recover_track

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("cloud", type=Path)
    ap.add_argument("--tracks", type=int, nargs="+", required=True)
    ap.add_argument("--png", type=Path, default=DOCS / "recovery_corner.png")
    args = ap.parse_args()

    seq, _, cloud, fp = detection_points(args.out, args.cloud)
    rp = RecoveryParams()
    fig, axes = plt.subplots(1, len(args.tracks), figsize=(6 * len(args.tracks), 6))
    rng = np.random.default_rng(0)
    for ax, tid in zip(np.atleast_1d(axes), args.tracks):
        track = result_track(seq, tid)
        rec = next((r for r in recover_track(track, fp, params=rp, sequence="z") if r.ok), None)
        if rec is None:
            raise SystemExit(f"{seq}: track {tid} has no fit")
        inl = rec.points[rec.fit.inliers]
        if len(inl) > 5000:
            inl = np.sort(rng.choice(inl, 5000, replace=False))
        q, m, ratio, true_arc = two_faces(rec.fit, np.asarray(cloud.xyz[inl], dtype=np.float64))
        ax.scatter(q[:m, 0], q[:m, 1], s=1.0, c="tab:blue", label=f"inliers, first face ({m:,})")
        ax.scatter(q[m:, 0], q[m:, 1], s=1.0, c="tab:orange", label=f"inliers, second face ({len(q) - m:,})")
        for part, colour in ((q[:m], "navy"), (q[m:], "darkred")):
            c = part.mean(axis=0)
            _, v = np.linalg.eigh(np.cov((part - c).T))
            d = v[:, 1]
            lo, hi = np.percentile((part - c) @ d, [5, 95])       # the face's extent, without its strays
            ax.plot(*np.c_[c + lo * d, c + hi * d], c=colour, lw=2.5, zorder=3)
        t = np.linspace(0, 2 * np.pi, 400)
        r = rec.fit.radius
        ax.plot(r * np.cos(t), r * np.sin(t), c="k", lw=1.0, label=f"the fit: r {r:.3f} m, {rec.fit.length:.2f} m long")
        bar = rp.max_two_face_ratio
        verdict = ("refused: the corner of a beam" if ratio < bar and true_arc >= rp.two_face_true_arc
                   else "kept")
        ax.set_title(f"track {tid}: two lines / circle rms {ratio:.2f} (a true arc as wide: {true_arc:.2f}); "
                     f"{verdict}", fontsize=9)
        ax.set_aspect("equal")
        ax.locator_params(nbins=6)
        ax.set_xlabel("across the axis (m)")
        ax.legend(fontsize=8, loc="lower left", markerscale=6)
    where = f"{args.out.resolve().parent.name}/{args.out.name}"
    fig.suptitle(f"{where}: fits seen along their axes, with the corner check's two faces", fontsize=10)
    fig.tight_layout()
    fig.savefig(args.png, dpi=110)
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
