"""slicetrack.slicing."""
