"""Shared geometry: points on primitive surfaces; boxes (IoU, NMS) and cylinder fits and matching follow."""
