"""Shared geometry: points on primitive surfaces (``sampling``), boxes: IoU and NMS (``boxes``), orientation
classes (``orientation``), cylinders: matching and frame crossing (``cylinders``) and fits (``cylinder_fit``)."""
