"""The 3D dock: the cloud (decimated for display), the current slice plane, and every track's boxes
lifted to 3D at their frames' heights; picking a point jumps to its slice.

Rendering needs an OpenGL context: a real display or Xvfb with ``QT_QPA_PLATFORM=xcb``.
"""

from __future__ import annotations

import time

import numpy as np
from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import QVBoxLayout, QWidget

from slicetrack.annotator.model import Document
from slicetrack.app.qt_util import track_colour
from slicetrack.geometry.cylinders import perpendicular_basis
from slicetrack.slicing.mapping import SliceMapping

__all__ = ["View3D", "box_outlines", "tube_arrays", "decimated", "MAX_DISPLAY_POINTS"]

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


def decimated(*arrays: np.ndarray, budget: int = MAX_DISPLAY_POINTS) -> tuple[np.ndarray, ...]:
    """Every k-th row of each array (the same rows), so that at most ``budget`` remain."""
    n = len(arrays[0])
    step = max(1, int(np.ceil(n / budget)))
    return tuple(a[::step] for a in arrays) if step > 1 else arrays


def tube_arrays(p0: np.ndarray, p1: np.ndarray, radius: np.ndarray, *, sections: int = 16
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Open tubes (side surfaces) of many cylinders, for one mesh and one actor.

    Parameters
    ----------
    p0, p1 : (n, 3) float64
        Axis end points.
    radius : (n,) float64
    sections : int
        Quads around each tube.

    Returns
    -------
    points : (2 sections n, 3) float64
    faces : (5 sections n,) int64
        VTK face cells ``[4, a, b, c, d]``.
    owner : (sections n,) int64
        Per face, the index of its cylinder.
    """
    p0, p1 = np.asarray(p0, float).reshape(-1, 3), np.asarray(p1, float).reshape(-1, 3)
    r = np.asarray(radius, float).reshape(-1)
    n, s = len(r), int(sections)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64)
    d = p1 - p0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    e1, e2 = perpendicular_basis(d)
    t = np.linspace(0, 2 * np.pi, s, endpoint=False)
    ring = (np.cos(t)[None, :, None] * e1[:, None] + np.sin(t)[None, :, None] * e2[:, None]) * r[:, None, None]
    pts = np.concatenate([p0[:, None] + ring, p1[:, None] + ring], axis=1).reshape(-1, 3)   # (n, 2s, 3)
    k = np.arange(s)
    base = (np.arange(n) * 2 * s)[:, None]
    a, b = base + k, base + (k + 1) % s
    faces = np.stack([np.full_like(a, 4), a, b, b + s, a + s], axis=-1).reshape(-1)
    owner = np.repeat(np.arange(n), s)
    return pts, faces.astype(np.int64), owner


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
        # no auto-update timer: it would render several times a second whatever changed (each render
        # of a large cloud costs tens of ms on a software renderer); views render when they change
        self.plotter = QtInteractor(self, auto_update=False)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.plotter.interactor)
        self.plotter.set_background("#15151a")
        self.offset = np.zeros(3)   # rendering happens relative to this (UTM clouds lose nothing)
        self._actors: dict[str, object] = {}
        #: the mesh behind each named actor (what is drawn, for inspection)
        self.meshes: dict[str, object] = {}
        self._render_pending = False
        self.last_render_ms = 0.0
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
        self._actors[name] = self.plotter.add_mesh(mesh, name=name, reset_camera=False, render=False, **kwargs)
        self.meshes[name] = mesh

    def set_cloud(self, xyz_abs: np.ndarray) -> int:
        """Show the cloud (absolute coordinates), decimated to :data:`MAX_DISPLAY_POINTS`; returns points drawn."""
        (pts,) = decimated(np.asarray(xyz_abs))
        self.offset = np.floor(pts.min(axis=0)) if len(pts) else np.zeros(3)
        cloud = self._pv.PolyData((pts - self.offset).astype(np.float32))
        cloud["height"] = cloud.points[:, 2]
        self._replace("cloud", cloud, scalars="height", cmap="gray", point_size=2, show_scalar_bar=False,
                      render_points_as_spheres=False, opacity=0.6, pickable=True)
        self.plotter.reset_camera()
        return len(pts)

    def set_cloud_colours(self, xyz_abs: np.ndarray, rgb: np.ndarray) -> int:
        """Show the cloud (absolute coordinates) with per-point colours ``(N, 3) uint8``, decimated
        like :meth:`set_cloud`; returns the points drawn."""
        pts, rgb = decimated(np.asarray(xyz_abs), np.asarray(rgb, np.uint8))
        first = "cloud" not in self._actors
        self.offset = np.floor(pts.min(axis=0)) if len(pts) and first else self.offset
        cloud = self._pv.PolyData((pts - self.offset).astype(np.float32))
        cloud["rgb"] = rgb
        self._replace("cloud", cloud, scalars="rgb", rgb=True, point_size=2, render_points_as_spheres=False,
                      opacity=1.0, pickable=True)   # translucent points would need depth sorting
        if first:
            self.plotter.reset_camera()
        return len(pts)

    def set_cylinders(self, p0: np.ndarray, p1: np.ndarray, radius: np.ndarray, rgb: np.ndarray, *,
                      name: str = "cylinders", opacity: float = 1.0, style: str = "surface") -> int:
        """Every cylinder as one mesh (one actor), each tube coloured ``rgb[i]`` ((n, 3) uint8); an
        empty set removes the actor. Returns the cylinders drawn."""
        pts, faces, owner = tube_arrays(p0, p1, radius)
        if not len(owner):
            self.clear(name)
            return 0
        mesh = self._pv.PolyData(pts - self.offset, faces=faces)
        mesh.cell_data["rgb"] = np.asarray(rgb, np.uint8)[owner]
        self._replace(name, mesh, scalars="rgb", rgb=True, opacity=opacity, style=style, pickable=True,
                      line_width=3 if style == "wireframe" else 1, show_scalar_bar=False)
        return len(np.asarray(radius).reshape(-1))

    def clear(self, name: str) -> None:
        """Remove one named actor (``"selected"``, ``"missed"``, ...) when shown."""
        if name in self._actors:
            self.plotter.remove_actor(self._actors.pop(name), render=False)
            self.meshes.pop(name, None)

    def look_at(self, point_abs: np.ndarray) -> None:
        """Turn the camera to look at a point (absolute coordinates), keeping its distance."""
        p = np.asarray(point_abs, float) - self.offset
        self.plotter.renderer.GetActiveCamera().SetFocalPoint(*p.tolist())   # no render of its own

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

    def schedule_render(self) -> None:
        """Render once when the event loop is next idle: many changes in one handler cost one
        render (a render of a large cloud on a software renderer takes a tenth of a second)."""
        if not self._render_pending:
            self._render_pending = True
            QTimer.singleShot(0, self._render_now)

    def _render_now(self) -> None:
        self._render_pending = False
        t = time.perf_counter()
        self.plotter.render()
        self.last_render_ms = (time.perf_counter() - t) * 1000

    def close_plotter(self) -> None:
        self.plotter.close()
