"""The 3D dock, rendered for real: run under Xvfb with QT_QPA_PLATFORM=xcb (``make test`` does)."""

from __future__ import annotations

import os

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
