"""slicetrack: cylinder detection by slicing, tracking and detection."""
__version__ = "0.1.0"
