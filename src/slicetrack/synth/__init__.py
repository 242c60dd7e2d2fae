"""Synthetic cylinders, rotated-cut ingredient patches (5.2.1) and synthetic plants with exact truth."""
