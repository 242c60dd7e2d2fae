"""The 3D dock, rendered for real: run under Xvfb with QT_QPA_PLATFORM=xcb (``make test`` does)."""

from __future__ import annotations

import os

import numpy as np
import pytest

pytestmark = pytest.mark.xvfb

if os.environ.get("QT_QPA_PLATFORM") != "xcb":
    pytest.skip("the 3D dock renders only under Xvfb with QT_QPA_PLATFORM=xcb", allow_module_level=True)

from PySide6.QtCore import QSettings  # noqa: E402

from slicetrack.cli import main  # noqa: E402


def test_3d_dock_shows_cloud_plane_tracks_and_picks(qtbot, tmp_path):
    from slicetrack.app.window import AnnotationWindow

    assert main(["synth", "scene", "--preset", "small", "--seed", "2", "-o", str(tmp_path / "scene"), "-q"]) == 0
    assert main(["synth", "sequence", str(tmp_path / "scene"), "-o", str(tmp_path / "seq"), "-q"]) == 0
    w = AnnotationWindow(tmp_path / "seq", settings=QSettings(str(tmp_path / "s.ini"), QSettings.Format.IniFormat))
    qtbot.addWidget(w)
    w.resize(1400, 900)
    w.show()
    qtbot.waitExposed(w)
    w.show_3d()
    qtbot.waitUntil(lambda: "cloud" in w.view3d._actors, timeout=60_000)
    assert {"plane", "tracks"} <= set(w.view3d._actors)
    img = w.view3d.plotter.screenshot(return_img=True)
    assert img is not None and img.std() > 1.0           # something was drawn
    # picking a point high up jumps to the frame at its height
    mapping = w.mapping
    target = 25
    p = mapping.pixel_to_world(10.0, 10.0, target)
    w.view3d._picked(p - w.view3d.offset)
    assert w.session.frame == target
    qtbot.waitUntil(lambda: not w._3d_timer.isActive(), timeout=2000)
    w.close()


def test_review_3d_cylinders_one_actor_selection_and_picking(qtbot, tmp_path):
    """Review's 3D dock: the labelled cloud, every cylinder in one actor, the selection outlined;
    P over a cylinder's surface selects it (and the slice view jumps to it)."""
    from slicetrack.app.review import open_review
    from slicetrack.app.window import AnnotationWindow

    out = tmp_path / "demo"
    assert main(["demo", "-q", "-o", str(out)]) == 0
    w = AnnotationWindow(settings=QSettings(str(tmp_path / "s.ini"), QSettings.Format.IniFormat))
    qtbot.addWidget(w)
    mode = open_review(w, out, truth=out / "truth.json")
    w.resize(1500, 950)
    w.show()
    qtbot.waitExposed(w)
    w.show_3d()
    qtbot.waitUntil(lambda: "cloud" in w.view3d._actors, timeout=60_000)
    r = mode.review
    assert w.view3d.meshes["cylinders"].n_cells == 16 * len(r.entries)       # one actor: 16 quads per tube
    assert "missed" in w.view3d._actors                          # the truth's missed pipes, in yellow
    img = w.view3d.plotter.screenshot(return_img=True)
    assert img is not None and img.std() > 1.0
    # P on the surface of a cylinder: it is selected everywhere
    cid = r.ids()[-1]
    c = r.cylinder(cid)
    d = c.axis
    side = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
    on_surface = c.midpoint + c.radius * side / np.linalg.norm(side)
    w.view3d._picked(on_surface - w.view3d.offset)
    assert r.selected == cid and "selected" in w.view3d._actors
    assert w.session.selected in r.tracks_of(cid, "z")
    # rejecting recolours by status in the same single actor
    mode.set_colour_mode("status")
    mode.set_status("rejected")
    rgb = np.asarray(w.view3d.meshes["cylinders"].cell_data["rgb"])
    assert len({tuple(x) for x in rgb}) == 2                     # pending and rejected
    w.close()
