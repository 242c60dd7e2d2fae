"""Label the main straight pipes of the real scan ``pump_room.e57`` with the annotation window, and
turn the labels into a truth cylinder list (``datasets/pump_room/truth.json``).

Run from the repository root (about a minute)::

    .venv/bin/python scripts/label_pump_room.py [--work /tmp/pump-label] [--out datasets/pump_room]

What it does, from scratch every time:

1. Slices the cloud twice with ``slicetrack slice`` (defaults: interval 0.1 m, half width 0.035 m,
   pixel 0.01 m): ``seq-z`` along z (the vertical pipes are rings) and ``seq-h1`` along the overhead
   run's own direction (0.612, 0.791, 0) (the room is rotated by about 52 degrees in xy; that run is a
   ring there).
2. Opens :class:`slicetrack.app.window.AnnotationWindow` offscreen on each sequence and labels the
   pipes through its UI only, with QTest mouse and key events as ``tests/test_app_annotate.py`` does:
   frames are changed with Home / PageDown / D, the view is zoomed with "+", boxes are drawn with W
   and a mouse drag, a track is deselected by a click on the background, the LK template tracker runs
   with F and its proposals are accepted with Enter, E ends a track, I sets the orientation and
   Ctrl+S saves ``SEQ/gt/`` (gt.txt, tracks.csv, keyframes.csv, labels.txt). Short tracks get two
   hand-drawn keyframes and the window's interpolation between them. The keyframe boxes below were
   read off the slice images (``SEQ/img1/*.png``, zoomed crops) by the person labelling, pipe by pipe.
3. Recovers every gt track to 3D with ``slicetrack.detection.recovery.recover_tracks`` (the points of
   ``SEQ/points.npz`` inside each box, a robust cylinder fit), without fusing tracks (the segments on
   either side of a valve are collinear and would fuse) and without cutting at flanges (the boxes
   already stop at the fittings). Writes ``truth.json`` (cylinders.json format, orientation against
   z), copies the gt text files and the small sequence metadata into ``OUT/seq-*/``, and draws check
   plots (top and side views, cross sections) into ``WORK/plots/``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CLOUD = (REPO.parent / "shared" / "data" / "real" / "pump_room.e57").resolve()

# ---------------------------------------------------------------------------------------------- labels
# Boxes are MOT (left, top, width, height): left = first pixel column + 1, top = first pixel row + 1.


@dataclass(frozen=True)
class PipeLabel:
    """One straight pipe segment to label in one sequence.

    keys : {frame: box}
        Hand-drawn keyframes. With ``lk`` the first one is drawn and the LK template tracker
        (F, Enter) proposes the following frames; E then ends the track at ``last``. Without ``lk``
        every key is drawn and the frames between are the window's interpolation.
    """

    name: str
    what: str
    keys: dict
    last: int
    lk: bool = False
    note: str = ""


SHORT = ("short (4 slices, 0.37 m) and partly hidden by the blower casing: its fitted axis leans about 5 "
         "degrees from vertical and its radius is less certain than those of the long runs")

SLICINGS = {
    # sequence name: slicing axis (the CLI's --axis)
    "seq-z": "z",
    "seq-h1": "0.612,0.791,0",
}

LABELS = {
    "seq-z": [
        # The two blowers' vertical discharge pipes (the photo in the E57 file: grey pipes rising
        # from the blue blowers to the ceiling). Only the side facing the scanner is scanned, so each
        # slice shows an arc of about 120-150 degrees, not a full ring.
        PipeLabel("A-upper",
                  "blower A's vertical discharge pipe above its valve (x -1.1, y -1.95; z 0.2 to 1.15 "
                  "where it passes behind the cable tray); arc at columns 174-190, rows 107-121",
                  keys={22: (174, 107, 17, 15)}, last=30, lk=True),
        PipeLabel("A-lower",
                  "blower A's discharge pipe between the blower outlet and the first flange below the "
                  "valve (z -1.1 to -0.8); the blower casing touches the arc's lower right end",
                  keys={8: (174, 110, 15, 12), 11: (174, 109, 15, 13)}, last=11, note=SHORT),
        PipeLabel("B-upper",
                  "blower B's vertical discharge pipe from the clamp at z 0.15 to the flange under the "
                  "top elbow (x 0.55, y -3.2; z 0.3 to 1.25)",
                  keys={22: (341, 237, 18, 10)}, last=31, lk=True),
        PipeLabel("B-lower",
                  "blower B's discharge pipe between the blower outlet and the first flange "
                  "(z -1.1 to -0.8)",
                  keys={8: (340, 240, 17, 9), 11: (340, 239, 18, 9)}, last=11, note=SHORT),
    ],
    "seq-h1": [
        PipeLabel("H1",
                  "the overhead horizontal run at z 1.53 (between the fitting at frame 3 and the elbow at "
                  "frames 19-20, about 1.5 m), along (0.61, 0.79, 0); arc at columns 178-196, rows 20-41",
                  keys={4: (178, 20, 19, 22)}, last=18, lk=True),
    ],
}

# Seen but not labelled (see datasets/pump_room/README.md): blower B's 0.35 m spool between the
# flanges at z -0.3 and 0.05 (two clean slices), the short overhead runs perpendicular to H1 (one is a
# 5-pixel sliver at the scan's edge, the other 0.3 m between a flange and an elbow whose cut drifts
# down frame by frame), the blowers' inlet drums, the motors, the cable tray and the panel posts.


# ---------------------------------------------------------------------------------------------- slicing
def slice_all(work: Path) -> dict[str, Path]:
    from slicetrack.cli import main as cli

    out = {}
    for name, axis in SLICINGS.items():
        seq = work / name
        if seq.exists():
            shutil.rmtree(seq)
        code = cli(["slice", str(CLOUD), "-o", str(seq), f"--axis={axis}", "-q"])
        if code != 0:
            raise SystemExit(f"slicing {name} failed ({code})")
        out[name] = seq
    return out


# ---------------------------------------------------------------------------------------------- the window
class Driver:
    """Drives one AnnotationWindow with QTest events (as tests/test_app_annotate.py does)."""

    ZOOM_KEYS = 6

    def __init__(self, app, window, shots: Path) -> None:
        self.app, self.w, self.shots = app, window, shots
        shots.mkdir(parents=True, exist_ok=True)

    # -- helpers
    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            self.app.processEvents()
            if time.monotonic() >= end:
                break
            time.sleep(0.005)

    def wait(self, cond, timeout: float = 30.0, what: str = "") -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise RuntimeError(f"timed out waiting for {what}")
            self.pump(0.01)

    def activate(self) -> None:
        from PySide6.QtWidgets import QApplication

        self.w.show()
        self.pump(0.1)
        self.w.windowHandle().requestActivate()
        self.wait(lambda: QApplication.activeWindow() is self.w, 10, "the window to become active")
        self.w.view.setFocus()
        self.pump(0.05)

    def key(self, key, modifier=None, times: int = 1) -> None:
        from PySide6.QtCore import Qt
        from PySide6.QtTest import QTest

        modifier = modifier if modifier is not None else Qt.KeyboardModifier.NoModifier
        for _ in range(times):
            QTest.keyClick(self.w.view, key, modifier)
        self.pump()

    def go_to(self, frame: int) -> None:
        from PySide6.QtCore import Qt

        self.key(Qt.Key.Key_Home)
        self.key(Qt.Key.Key_PageDown, times=(frame - 1) // 10)
        self.key(Qt.Key.Key_D, times=(frame - 1) % 10)
        assert self.w.session.frame == frame, (self.w.session.frame, frame)

    def vp(self, x: float, y: float):
        from PySide6.QtCore import QPointF

        return self.w.view.mapFromScene(QPointF(x, y))

    def zoom_on(self, box) -> None:
        """Fit the frame (0), centre the box, zoom in with "+"."""
        from PySide6.QtCore import QPointF, Qt

        l, t, bw, bh = box
        self.key(Qt.Key.Key_0)
        centre = QPointF(l - 1 + bw / 2, t - 1 + bh / 2)
        self.w.view.centerOn(centre)
        self.key(Qt.Key.Key_Plus, times=self.ZOOM_KEYS)
        self.w.view.centerOn(centre)
        self.pump()

    def drag(self, a, b) -> None:
        from PySide6.QtCore import QPoint, Qt
        from PySide6.QtTest import QTest

        vp = self.w.view.viewport()
        QTest.mousePress(vp, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, a)
        for s in np.linspace(0, 1, 6)[1:]:
            x, y = a.x() + (b.x() - a.x()) * s, a.y() + (b.y() - a.y()) * s
            QTest.mouseMove(vp, QPoint(int(round(x)), int(round(y))))
        QTest.mouseRelease(vp, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, b)
        self.pump()

    def deselect(self) -> None:
        """A click on the background (not in draw mode): the next box starts a new track."""
        from PySide6.QtCore import QPoint, Qt
        from PySide6.QtTest import QTest

        assert not self.w.view.draw_mode
        QTest.mouseClick(self.w.view.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                         QPoint(8, 8))
        self.pump()
        assert self.w.session.selected is None

    def draw(self, box) -> int:
        """W, then drag from the box's top-left corner to its bottom-right one; returns the track."""
        from PySide6.QtCore import Qt

        l, t, bw, bh = box
        self.key(Qt.Key.Key_W)
        assert self.w.view.draw_mode
        self.drag(self.vp(l - 1, t - 1), self.vp(l - 1 + bw, t - 1 + bh))
        tid = self.w.session.selected
        got = self.w.doc.track(tid).box_at(self.w.session.frame)
        assert got is not None and got[1] and got[0].as_tuple() == tuple(map(float, box)), (got, box)
        return tid

    def shot(self, name: str) -> Path:
        path = self.shots / f"{name}.png"
        self.w.grab().save(str(path))
        return path

    # -- one pipe
    def label(self, pipe: PipeLabel) -> int:
        from PySide6.QtCore import Qt

        frames = sorted(pipe.keys)
        n_before = len(self.w.doc.tracks)
        self.deselect()
        tid = None
        for k, f in enumerate(frames if not pipe.lk else frames[:1]):
            self.go_to(f)
            self.zoom_on(pipe.keys[f])
            got = self.draw(pipe.keys[f])
            if tid is None:
                tid = got
                assert len(self.w.doc.tracks) == n_before + 1, "the first box did not start a new track"
            assert got == tid, "a keyframe went to another track"
            self.shot(f"{self.w.folder.path.name}-{pipe.name}-key{f}")
        if pipe.lk:
            self.key(Qt.Key.Key_F)                      # LK template tracking forward
            self.wait(lambda: bool(self.w.session.proposals), 60, f"LK proposals for {pipe.name}")
            proposed = sorted(self.w.session.proposals)
            if proposed[-1] < pipe.last:
                raise RuntimeError(f"{pipe.name}: LK stopped at frame {proposed[-1]} before {pipe.last}")
            self.go_to(pipe.last)
            self.shot(f"{self.w.folder.path.name}-{pipe.name}-proposals{pipe.last}")
            self.key(Qt.Key.Key_Return)                 # accept
            assert not self.w.session.proposals
            self.key(Qt.Key.Key_E)                      # end the track here (drops what LK saw beyond)
        track = self.w.doc.track(tid)
        assert track.span() == (frames[0], pipe.last), (pipe.name, track.span())
        self.key(Qt.Key.Key_I)                          # a ring in its own slicing: invariant
        assert self.w.doc.track(tid).orientation == "invariant"
        return tid


def label_all(seqs: dict[str, Path], work: Path) -> dict[str, dict[int, PipeLabel]]:
    """Label every sequence through the window; returns track id -> label per sequence."""
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6.QtCore import QSettings, Qt
    from PySide6.QtWidgets import QApplication

    from slicetrack.app.window import AnnotationWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    settings_file = work / "annotate-settings.ini"
    settings_file.unlink(missing_ok=True)
    settings = QSettings(str(settings_file), QSettings.Format.IniFormat)
    out = {}
    for name, seq in seqs.items():
        if (seq / "gt").exists():
            shutil.rmtree(seq / "gt")
        window = AnnotationWindow(seq, settings=settings)
        window.resize(1300, 900)
        d = Driver(app, window, work / "shots")
        d.activate()
        ids = {}
        for pipe in LABELS[name]:
            ids[d.label(pipe)] = pipe
        d.key(Qt.Key.Key_0)
        d.key(Qt.Key.Key_S, Qt.KeyboardModifier.ControlModifier)   # save gt/
        assert (seq / "gt" / "gt.txt").exists() and not window.dirty, "saving failed"
        d.go_to(LABELS[name][0].last)
        d.shot(f"{name}-saved")
        window.close()
        d.pump(0.05)
        out[name] = ids
    return out


# ---------------------------------------------------------------------------------------------- recovery
def read_tracks(seq: Path):
    """mdp.Track objects from a sequence's gt (every box, interpolated ones too)."""
    from slicetrack.datasets.sequence import SequenceFolder
    from slicetrack.detection.mdp import Track

    folder = SequenceFolder(seq)
    gt = folder.read_gt()
    labels = {t.id: t for t in folder.read_tracks()}
    tracks = []
    for tid in sorted(set(gt.ids.tolist())):
        rows = gt.select(gt.ids == tid)
        order = np.argsort(rows.frame)
        frames = rows.frame[order].astype(np.int64)
        assert np.all(np.diff(frames) == 1), f"{seq.name} track {tid}: gaps"
        n = len(frames)
        tracks.append(Track(int(tid), labels[tid].orientation == "variant", frames,
                            rows.boxes[order].astype(np.float64), np.ones(n), np.ones(n, bool), None))
    return folder, tracks


def recover_all(seqs: dict[str, Path], labels: dict[str, dict[int, PipeLabel]]):
    from slicetrack.datasets.clouds import read_cloud
    from slicetrack.detection.recovery import RecoveryParams, recover_tracks
    from slicetrack.geometry.orientation import axis_angle_deg, orientation_of
    from slicetrack.slicing.mapping import SliceMapping

    cloud = read_cloud(CLOUD)
    xyz, origin = cloud.xyz, np.asarray(cloud.origin, dtype=np.float64)
    params = RecoveryParams(fuse=False, split_at_flanges=False)
    rows = []
    for name, seq in seqs.items():
        folder, tracks = read_tracks(seq)
        mapping = SliceMapping.from_json(folder.slices_json())
        offsets, indices = folder.point_index()
        res = recover_tracks(tracks, xyz, origin, mapping, offsets, indices, params=params)
        if res.failures:
            raise RuntimeError(f"{name}: tracks without a cylinder: "
                               + "; ".join(f"{r.tracks}: {r.reason}" for r in res.failures))
        by_id = {c.id: c for c in res.cylinders}
        for t in tracks:
            c = by_id[res.cylinder_of_track[t.id]]
            p0, p1 = np.asarray(c.p0, float), np.asarray(c.p1, float)
            if (p1 - p0) @ mapping.axis < 0:            # p0 first along the slicing axis
                p0, p1 = p1, p0
            axis = (p1 - p0) / np.linalg.norm(p1 - p0)
            pipe = labels[name][t.id]
            rows.append({
                "id": len(rows) + 1,
                "p0": [round(float(v), 5) for v in p0], "p1": [round(float(v), 5) for v in p1],
                "radius": round(float(c.radius), 5),
                "orientation": orientation_of(axis, np.array([0.0, 0.0, 1.0])),
                "n_points": int(c.n_points), "score": 1.0,
                "name": pipe.name, "what": pipe.what, "note": pipe.note, "sequence": name, "track": int(t.id),
                "frames": [int(t.frames[0]), int(t.frames[-1])],
                "length": round(float(np.linalg.norm(p1 - p0)), 4),
                "angle_to_z_deg": round(float(axis_angle_deg(axis, np.array([0.0, 0.0, 1.0]))), 2),
            })
    return cloud, rows


# ---------------------------------------------------------------------------------------------- plots
def plot_truth(xyz: np.ndarray, rows: list[dict], out: Path, overview: Path | None = None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    sub = xyz[rng.choice(len(xyz), min(len(xyz), 60_000), replace=False)]
    colours = plt.cm.tab10(np.arange(len(rows)) % 10)
    paths = []
    fig, axs = plt.subplots(1, 3, figsize=(27, 10))
    for ax, (i, j, title) in zip(axs, [(0, 1, "top view (x, y)"), (0, 2, "side view (x, z)"),
                                       (1, 2, "side view (y, z)")]):
        ax.scatter(sub[:, i], sub[:, j], s=0.15, c="0.65", rasterized=True)
        for r, col in zip(rows, colours):
            p0, p1, rad = np.array(r["p0"]), np.array(r["p1"]), r["radius"]
            a, b = np.array([p0[i], p0[j]]), np.array([p1[i], p1[j]])
            d = b - a
            n = np.array([-d[1], d[0]])
            n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-9 else np.array([1.0, 0])
            if np.linalg.norm(d) < rad:            # seen end-on: a circle
                ax.add_patch(plt.Circle(a, rad, fill=False, color=col, lw=2))
            else:
                poly = np.array([a + rad * n, b + rad * n, b - rad * n, a - rad * n, a + rad * n])
                ax.plot(poly[:, 0], poly[:, 1], color=col, lw=1.6)
                ax.plot([a[0], b[0]], [a[1], b[1]], color=col, lw=0.8, ls="--")
            m = (a + b) / 2
            ax.annotate(f"{r['id']} {r['name']}", m, xytext=(6, 6), textcoords="offset points", color=col,
                        fontsize=11, weight="bold")
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    p = out / "truth_views.png"
    fig.savefig(p, dpi=60)
    paths.append(p)
    if overview is not None:
        fig.savefig(overview, dpi=40)
    plt.close(fig)

    # per cylinder: its points near the axis in the cylinder's frame (cross section, and along the axis)
    fig, axs = plt.subplots(2, len(rows), figsize=(4.2 * len(rows), 8.5), squeeze=False)
    for k, (r, col) in enumerate(zip(rows, colours)):
        p0, p1, rad = np.array(r["p0"]), np.array(r["p1"]), r["radius"]
        axis = (p1 - p0) / np.linalg.norm(p1 - p0)
        e1 = np.cross(axis, [0, 0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        q = xyz - p0
        t = q @ axis
        x1, x2 = q @ e1, q @ e2
        rho = np.hypot(x1, x2)
        L = np.linalg.norm(p1 - p0)
        near = (t > -0.25) & (t < L + 0.25) & (rho < 2.5 * rad)
        inside = near & (t >= 0) & (t <= L)
        ax = axs[0, k]
        ax.scatter(x1[inside], x2[inside], s=0.5, c="0.3")
        ax.add_patch(plt.Circle((0, 0), rad, fill=False, color=col, lw=2))
        ax.set_aspect("equal")
        ax.set_title(f"{r['id']} {r['name']}: r = {rad:.3f} m\ncross section (points between the ends)")
        lim = 2.5 * rad
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.grid(True, alpha=0.3)
        ax = axs[1, k]
        ax.scatter(t[near], x1[near], s=0.5, c="0.3")
        ax.plot([0, L, L, 0, 0], [-rad, -rad, rad, rad, -rad], color=col, lw=1.5)
        ax.set_title(f"along the axis: length {L:.2f} m")
        ax.set_xlabel("t along the axis, m")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    p = out / "truth_sections.png"
    fig.savefig(p, dpi=60)
    plt.close(fig)
    paths.append(p)
    return paths


# ---------------------------------------------------------------------------------------------- output
def write_outputs(seqs: dict[str, Path], rows: list[dict], cloud, out: Path) -> Path:
    from slicetrack.datasets.cylinders_file import write_cylinders_json

    out.mkdir(parents=True, exist_ok=True)
    sequences = {}
    for name, seq in seqs.items():
        dest = out / name
        if dest.exists():
            shutil.rmtree(dest)
        (dest / "gt").mkdir(parents=True)
        for f in ("gt.txt", "labels.txt", "tracks.csv", "keyframes.csv"):
            shutil.copy2(seq / "gt" / f, dest / "gt" / f)
        for f in ("seqinfo.ini", "slices.json"):
            shutil.copy2(seq / f, dest / f)
        sj = json.loads((seq / "slices.json").read_text())
        sequences[name] = {"axis": SLICINGS[name], "frames": sj["frames"], "interval": sj["interval"],
                           "half_width": sj["half_width"], "pixel": sj["pixel"]}
        source = sj["source"]
    meta = {
        "units": "m",
        "source": {"path": "shared/data/real/pump_room.e57", "points": source["points"], "hash": source["hash"]},
        "truth": ("labelled by hand in the slicetrack annotation window (scripts/label_pump_room.py), "
                  "recovered with slicetrack.detection.recovery.recover_tracks (no fusion, no flange cuts)"),
        "orientation_against": [0.0, 0.0, 1.0],
        "sequences": sequences,
    }
    return write_cylinders_json(out / "truth.json", rows, meta=meta)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", default="/tmp/pump-label", help="sequences, screenshots and plots (default %(default)s)")
    ap.add_argument("--out", default=str(REPO / "datasets" / "pump_room"), help="truth.json and gt copies")
    args = ap.parse_args(argv)
    work, out = Path(args.work), Path(args.out)
    work.mkdir(parents=True, exist_ok=True)
    seqs = slice_all(work)
    labels = label_all(seqs, work)
    cloud, rows = recover_all(seqs, labels)
    path = write_outputs(seqs, rows, cloud, out)
    plots = plot_truth(np.asarray(cloud.xyz, dtype=np.float64) + np.asarray(cloud.origin, dtype=np.float64),
                       rows, work / "plots", overview=out / "truth_views.png")
    print(f"wrote {path}")
    for r in rows:
        print(f"  {r['id']} {r['name']:8s} {r['sequence']:6s} track {r['track']} frames {r['frames']} "
              f"r {r['radius']:.3f} m  length {r['length']:.2f} m  {r['angle_to_z_deg']:.1f} deg to z  "
              f"{r['n_points']} points")
    print("plots: " + ", ".join(map(str, plots)) + f"; screenshots in {work / 'shots'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
