"""The 3D dock: the cloud (decimated for display), the current slice plane, and every track's boxes
lifted to 3D at their frames' heights; picking a point jumps to its slice.

Rendering needs an OpenGL context: a real display or Xvfb with ``QT_QPA_PLATFORM=xcb``.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import Signal
from PySide6.QtWidgets import QVBoxLayout, QWidget

from slicetrack.annotator.model import Document
from slicetrack.app.qt_util import track_colour
from slicetrack.slicing.mapping import SliceMapping

__all__ = ["View3D", "box_outlines", "MAX_DISPLAY_POINTS"]

#: Points drawn at most; larger clouds are decimated evenly.
MAX_DISPLAY_POINTS = 1_500_000


def box_outlines(doc: Document, mapping: SliceMapping) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every track's boxes as 3D rectangles on their frames' planes.

    Returns
    -------
    points : (4 n, 3) float64
        Corners, absolute coordinates.
    lines : (6 n,) int64
        VTK polyline cells ``[5, i0, i1, i2, i3, i0]``: each rectangle closed on its first corner.
    colours : (n, 3) uint8
        Per box, its track's colour.
    """
    corners, colours = [], []
    for tid, track in doc.tracks.items():
        c = track_colour(tid)
        rgb = (c.red(), c.green(), c.blue())
        for f in track.frames():
            b = track.box_at(f)[0]
            x0, y0 = b.left - 1, b.top - 1
            cols = np.array([x0, x0 + b.width, x0 + b.width, x0])
            rows = np.array([y0, y0, y0 + b.height, y0 + b.height])
            corners.append(mapping.pixel_to_world(cols, rows, np.full(4, f)))
            colours.append(rgb)
    n = len(corners)
    if not n:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, 3), np.uint8)
    pts = np.concatenate(corners)
    base = np.arange(n)[:, None] * 4
    cells = np.concatenate([np.full((n, 1), 5), base + np.array([0, 1, 2, 3, 0])], axis=1).ravel()
    return pts, cells.astype(np.int64), np.asarray(colours, np.uint8)


class View3D(QWidget):
    """The 3D view (pyvistaqt).

    Signals
    -------
    pointPicked(float, float, float)
        Absolute coordinates of a picked point.
    """

    pointPicked = Signal(float, float, float)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        import pyvista as pv
        from pyvistaqt import QtInteractor

        self._pv = pv
        self.plotter = QtInteractor(self)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.plotter.interactor)
        self.plotter.set_background("#15151a")
        self.offset = np.zeros(3)   # rendering happens relative to this (UTM clouds lose nothing)
        self._actors: dict[str, object] = {}
        self.plotter.enable_point_picking(callback=self._picked, show_message=False, left_clicking=False,
                                          show_point=False, use_picker=True)

    def _picked(self, point, *args) -> None:
        if point is None:
            return
        p = np.asarray(point, float) + self.offset
        self.pointPicked.emit(float(p[0]), float(p[1]), float(p[2]))

    def _replace(self, name: str, mesh, **kwargs) -> None:
        if name in self._actors:
            self.plotter.remove_actor(self._actors[name], render=False)
        self._actors[name] = self.plotter.add_mesh(mesh, name=name, reset_camera=False, **kwargs)

    def set_cloud(self, xyz_abs: np.ndarray) -> int:
        """Show the cloud (absolute coordinates), decimated to :data:`MAX_DISPLAY_POINTS`; returns points drawn."""
        pts = np.asarray(xyz_abs)
        if len(pts) > MAX_DISPLAY_POINTS:
            pts = pts[:: int(np.ceil(len(pts) / MAX_DISPLAY_POINTS))]
        self.offset = np.floor(pts.min(axis=0)) if len(pts) else np.zeros(3)
        cloud = self._pv.PolyData((pts - self.offset).astype(np.float32))
        cloud["height"] = cloud.points[:, 2]
        self._replace("cloud", cloud, scalars="height", cmap="gray", point_size=2, show_scalar_bar=False,
                      render_points_as_spheres=False, opacity=0.6, pickable=True)
        self.plotter.reset_camera()
        return len(pts)

    def set_plane(self, mapping: SliceMapping, frame: int) -> None:
        """The plane of frame ``frame``."""
        w, h = mapping.width, mapping.height
        corners = mapping.pixel_to_world(np.array([0, w, w, 0]), np.array([0, 0, h, h]), np.full(4, frame))
        quad = self._pv.PolyData(corners - self.offset, faces=np.array([4, 0, 1, 2, 3]))
        self._replace("plane", quad, color="#3d7bd9", opacity=0.25, pickable=False)

    def set_tracks(self, doc: Document, mapping: SliceMapping) -> int:
        """Every track's boxes as 3D rectangles; returns the number of boxes drawn."""
        pts, cells, colours = box_outlines(doc, mapping)
        if not len(colours):
            if "tracks" in self._actors:
                self.plotter.remove_actor(self._actors.pop("tracks"))
            return 0
        mesh = self._pv.PolyData(pts - self.offset, lines=cells)
        mesh.cell_data["rgb"] = colours
        self._replace("tracks", mesh, scalars="rgb", rgb=True, line_width=2, pickable=False)
        return len(colours)

    def render(self) -> None:
        self.plotter.render()

    def close_plotter(self) -> None:
        self.plotter.close()
