"""``MODEL/tracker/``: the MDP's SVMs and thresholds as ``model.json`` + ``arrays.npz`` (no pickle)."""

from __future__ import annotations

from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from slicetrack.detection.mdp import TrackerModel, TrackerParams
from slicetrack.detection.mdp_features import ASSOCIATION_NAMES
from slicetrack.detection.model_files import read_index, read_part, write_part
from slicetrack.detection.template_tracker import LKParams
from slicetrack.errors import ModelError, ParameterError

__all__ = ["TRACKER_FORMAT", "save_tracker", "load_tracker", "tracker_dir"]

TRACKER_FORMAT = 1


def save_tracker(path: str | Path, model: TrackerModel, *, provenance: dict | None = None) -> Path:
    """Write a tracker part (``path`` is the part's own folder, e.g. ``MODEL/tracker``)."""
    params = {"tracker": asdict(model.params), "lk": asdict(model.lk), "max_size": list(model.max_size),
              "max_score": float(model.max_score), "association_features": list(ASSOCIATION_NAMES),
              "positive_features": ["x/W", "y/H", "w/max_w", "h/max_h", "score/max_score", "variant"]}
    arrays = {"positive_w": model.positive_w, "positive_b": np.array([model.positive_b]),
              "offline_w": model.offline_w, "offline_b": np.array([model.offline_b])}
    return write_part(path, kind="tracker", version=TRACKER_FORMAT, params=params, arrays=arrays,
                      provenance=provenance)


def _dataclass(cls, doc: dict, where: str):
    names = {f.name for f in fields(cls)}
    unknown = set(doc) - names
    if unknown:
        raise ModelError(f"{where}: unknown {cls.__name__} keys {sorted(unknown)}")
    try:
        return cls(**doc)
    except (TypeError, ParameterError) as exc:
        raise ModelError(f"{where}: bad {cls.__name__} ({exc})") from None


def tracker_dir(model_dir: str | Path) -> Path:
    """The tracker part of a model: ``MODEL/tracker`` of a full model, or the part folder itself."""
    model_dir = Path(model_dir)
    if (model_dir / "model.json").exists():
        try:
            index = read_index(model_dir)
        except ModelError:
            return model_dir
        part = index.get("parts", {}).get("tracker")
        if part is None:
            raise ModelError(f"{model_dir / 'model.json'}: this model has no tracker part "
                             "(train one with `slicetrack train tracker`)")
        return model_dir / part
    return model_dir


def load_tracker(model_dir: str | Path) -> tuple[TrackerModel, dict]:
    """The tracker of a model directory (full model or part).

    Raises
    ------
    ModelError
        No tracker part, missing or corrupt files, another format version, arrays of the wrong size.
    """
    path = tracker_dir(model_dir)
    doc, arrays = read_part(path, kind="tracker", version=TRACKER_FORMAT)
    where = str(path / "model.json")
    p = doc.get("params", {})
    try:
        model = TrackerModel(arrays["positive_w"], float(arrays["positive_b"][0]), arrays["offline_w"],
                             float(arrays["offline_b"][0]), tuple(p["max_size"]), float(p["max_score"]),
                             _dataclass(TrackerParams, p["tracker"], where), _dataclass(LKParams, p["lk"], where))
    except KeyError as exc:
        raise ModelError(f"{path}: missing {exc} in the tracker files") from None
    except (ParameterError, IndexError, TypeError, ValueError) as exc:
        raise ModelError(f"{path / 'arrays.npz'}: bad tracker arrays ({exc})") from None
    return model, doc
