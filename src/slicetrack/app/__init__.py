"""The desktop app; the only package that imports PySide6, pyvista and pyvistaqt."""
