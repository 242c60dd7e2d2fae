"""Error types shared by every layer.

Every failure caused by bad input (a file, a parameter, a folder) raises a subclass of
:class:`SlicetrackError`; the command line turns it into one line naming the culprit and exit code 2.
Anything else escaping is a bug.
"""

from __future__ import annotations

__all__ = [
    "SlicetrackError",
    "CloudFormatError",
    "EmptyCloudError",
    "ParameterError",
    "SequenceError",
    "MotFormatError",
    "ModelError",
    "require_positive",
]


class SlicetrackError(Exception):
    """Base of all expected, user-facing failures."""


class CloudFormatError(SlicetrackError):
    """A point-cloud file is missing, unreadable, truncated, malformed or of an unknown format."""


class EmptyCloudError(SlicetrackError):
    """A point cloud holds no finite point."""


class ParameterError(SlicetrackError, ValueError):
    """A parameter is out of its valid range."""


class SequenceError(SlicetrackError):
    """A sequence folder is malformed, incomplete, or clashes with what is asked of it."""


class MotFormatError(SlicetrackError):
    """A MOTChallenge text file (gt, det, results) or one of its sidecars is malformed."""


class ModelError(SlicetrackError):
    """A model directory is missing, corrupt, of another format version, or does not fit the data."""


def require_positive(obj: object, names: tuple[str, ...], *, what: str = "", unit: str = "") -> None:
    """Raise :class:`ParameterError` unless each named attribute of ``obj`` is a finite number > 0.

    The message names the option as a user types it (``half-width``), with ``what`` before it.
    """
    import math

    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
            label = f"{what} {name.replace('_', '-')}".strip()
            raise ParameterError(f"{label} {value!r}: must be a positive number{f' ({unit})' if unit else ''}")
