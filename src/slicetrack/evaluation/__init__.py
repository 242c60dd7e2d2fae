"""slicetrack.evaluation."""
