"""The Qt-free annotation document: tracks, boxes, orientation labels, keyframes, undo commands."""
