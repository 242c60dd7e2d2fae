"""The paper's ratios (7.2), MOT metrics and proposal recall."""
from slicetrack.evaluation.tracks import TrackMetrics, evaluate_sequence_tracks, evaluate_tracks, format_metrics  # noqa: F401
from slicetrack.evaluation.cylinders import CylinderEvaluation, evaluate_cylinders  # noqa: F401
