"""Saving and loading the cascade detector as ``MODEL/detector/`` (model.json + arrays.npz)."""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import numpy as np

from slicetrack.detection.cascade import CascadeDetector, Thresholds
from slicetrack.detection.ferns import FernEnsemble
from slicetrack.detection.model_files import read_index, read_part, write_index, write_part
from slicetrack.detection.parts import PartModel
from slicetrack.detection.rings import RingParams, RingStage
from slicetrack.detection.strips import StripParams, StripStage
from slicetrack.detection.windows import WindowParams
from slicetrack.detection.trees import BoostedTrees
from slicetrack.errors import ModelError, ParameterError

__all__ = ["save_detector", "load_detector", "DETECTOR_VERSION", "check_rendering"]

DETECTOR_VERSION = 1


def _finite(x: float) -> float | str:
    return x if math.isfinite(x) else ("-inf" if x < 0 else "inf")


def save_detector(model_dir: str | Path, detector: CascadeDetector, *, pixel: float, render: dict,
                  provenance: dict) -> Path:
    """Write ``model_dir/detector/`` and the model index naming it."""
    model_dir = Path(model_dir)
    arrays = {f"parts.{k}": v for k, v in detector.parts.get_arrays().items()}
    arrays.update({f"ferns.{k}": v for k, v in detector.ferns.get_arrays().items()})
    arrays["orientation"] = detector.orientation
    if detector.verifier is not None:
        arrays.update({f"verifier.{k}": v for k, v in detector.verifier.get_arrays().items()})
    if detector.strips is not None:
        arrays.update({f"strips.{k}": v for k, v in detector.strips.trees.get_arrays().items()})
        if detector.strips.context is not None:
            arrays.update({f"strips_context.{k}": v for k, v in detector.strips.context.get_arrays().items()})
    w = asdict(detector.windows)
    w["aspects"] = list(w["aspects"])
    params = {"parts": detector.parts.get_params(), "ferns": detector.ferns.get_params(), "windows": w,
              "thresholds": {k: [float(x) for x in v] if isinstance(v, tuple) else _finite(v)
                             for k, v in asdict(detector.thresholds).items()},
              "pixel": pixel, "render": render,
              "verifier": detector.verifier.get_params() if detector.verifier is not None else None,
              "profiles": detector.profiles, "extend_arcs": detector.extend,
              "strips": None if detector.strips is None else {
                  "params": detector.strips.params.to_json(), "trees": detector.strips.trees.get_params(),
                  "context": None if detector.strips.context is None else detector.strips.context.get_params()},
              "rings": None if detector.rings is None else detector.rings.params.to_json()}
    write_part(model_dir / "detector", kind="detector", version=DETECTOR_VERSION, params=params, arrays=arrays,
               provenance=provenance)
    parts = {"detector": "detector"}
    if (model_dir / "tracker").is_dir():
        parts["tracker"] = "tracker"
    write_index(model_dir, parts, provenance={"detector": provenance.get("summary", "")})
    return model_dir


def load_detector(model_dir: str | Path) -> tuple[CascadeDetector, dict]:
    """The detector of a model directory (the full model's, or a bare ``detector/`` part) and its
    ``model.json`` document."""
    model_dir = Path(model_dir)
    part = model_dir / "detector" if (model_dir / "detector").is_dir() else model_dir
    if part != model_dir:
        read_index(model_dir)
    doc, arrays = read_part(part, kind="detector", version=DETECTOR_VERSION)
    try:
        p = doc["params"]
        parts = PartModel.from_arrays(p["parts"], {k[6:]: v for k, v in arrays.items() if k.startswith("parts.")})
        ferns = FernEnsemble.from_arrays(p["ferns"], {k[6:]: v for k, v in arrays.items() if k.startswith("ferns.")})
        w = dict(p["windows"])
        w["aspects"] = tuple(w["aspects"])
        w["links"] = tuple(tuple(int(v) for v in k) for k in w.get("links", ()))
        thresholds = Thresholds(**{k: tuple(float(x) for x in v) if isinstance(v, list) else float(v)
                                   for k, v in p["thresholds"].items()})
        verifier = None
        if p.get("verifier") is not None:
            verifier = BoostedTrees.from_arrays(p["verifier"], {k[9:]: v for k, v in arrays.items()
                                                                if k.startswith("verifier.")})
        strips = None
        if p.get("strips") is not None:
            trees = BoostedTrees.from_arrays(p["strips"]["trees"], {k[7:]: v for k, v in arrays.items()
                                                                    if k.startswith("strips.")})
            context = None
            if p["strips"].get("context") is not None:       # models before the context trees have none
                context = BoostedTrees.from_arrays(p["strips"]["context"], {
                    k[15:]: v for k, v in arrays.items() if k.startswith("strips_context.")})
            strips = StripStage(StripParams.from_json(p["strips"]["params"]), trees, pixel=float(p["pixel"]),
                                context=context)
        rings = None
        if p.get("rings") is not None:                     # models before the ring stage have none
            rings = RingStage(RingParams.from_json(p["rings"]), pixel=float(p["pixel"]))
        detector = CascadeDetector(parts, ferns, arrays["orientation"], thresholds=thresholds,
                                   windows=WindowParams(**w), verifier=verifier,
                                   profiles=bool(p.get("profiles", False)),
                                   extend=bool(p.get("extend_arcs", False)), strips=strips, rings=rings)
        if verifier is not None and verifier.n_features_ != detector.n_verifier_features:
            raise ValueError(f"the verifier reads {verifier.n_features_} features, the stages give "
                             f"{detector.n_verifier_features}")
    except (KeyError, TypeError, ValueError, ParameterError) as exc:
        raise ModelError(f"{part / 'model.json'}: incomplete or inconsistent ({exc})") from None
    return detector, doc


def check_rendering(doc: dict, *, pixel: float, render: dict, where: str) -> None:
    """Refuse data rendered at another pixel size or grey mapping than the model's."""
    p = doc["params"]
    if not np.isclose(p["pixel"], pixel, rtol=1e-6):
        raise ModelError(f"{where}: rendered at {pixel:g} m pixels, the model at {p['pixel']:g} m")
    keys = ("mode", "saturate", "floor_level")
    if any(p["render"].get(k) != render.get(k) for k in keys):
        raise ModelError(f"{where}: grey mapping {dict((k, render.get(k)) for k in keys)} differs from the "
                         f"model's {dict((k, p['render'].get(k)) for k in keys)}")
