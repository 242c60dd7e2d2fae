"""slicetrack.detection."""
