"""slicetrack.trainer."""
