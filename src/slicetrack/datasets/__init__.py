"""slicetrack.datasets."""
