"""slicetrack.synth."""
