"""slicetrack.annotator."""
