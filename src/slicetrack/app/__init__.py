"""slicetrack.app."""
