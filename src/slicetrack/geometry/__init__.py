"""slicetrack.geometry."""
