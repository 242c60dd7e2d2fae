"""Scene presets and the parameters of a synthetic plant."""

from __future__ import annotations

from dataclasses import dataclass, replace

from slicetrack.errors import ParameterError

__all__ = ["ScenePreset", "PRESETS", "get_preset"]


@dataclass(frozen=True)
class ScenePreset:
    """What a synthetic plant of one size holds.

    Parameters
    ----------
    name : str
    size : (float, float, float)
        Extent x, y, z in metres.
    cylinders : int
        Truth cylinders to lay out (pipe segments, vessel and tank shells, columns); the layout
        stops at this count or when no more fit.
    points : int
        Points to scan at density 1 (the ray step is chosen for it).
    stations : int
        Scanner stations.
    vessels, drums, spheres, pumps : int
        Equipment counts.
    bays : (int, int)
        Bays of the steel pipe rack in x and y.
    levels : int
        Rack levels (each with beams, a platform and pipes on it).
    """

    name: str
    size: tuple[float, float, float]
    cylinders: int
    points: int
    stations: int
    vessels: int
    drums: int
    spheres: int
    pumps: int
    bays: tuple[int, int]
    levels: int

    def __post_init__(self) -> None:
        if min(self.size) <= 2:
            raise ParameterError(f"scene size {self.size}: every side must exceed 2 m")
        if self.cylinders < 1 or self.points < 1000 or self.stations < 1:
            raise ParameterError("a preset needs at least one cylinder, 1000 points and one station")


PRESETS = {
    "small": ScenePreset("small", (10.0, 8.0, 6.0), cylinders=24, points=700_000, stations=2, vessels=1,
                         drums=1, spheres=1, pumps=2, bays=(2, 1), levels=1),
    "medium": ScenePreset("medium", (18.0, 14.0, 12.0), cylinders=110, points=10_000_000, stations=4,
                          vessels=3, drums=2, spheres=1, pumps=4, bays=(3, 2), levels=2),
    "large": ScenePreset("large", (33.0, 25.0, 26.0), cylinders=330, points=110_000_000, stations=8,
                         vessels=6, drums=4, spheres=2, pumps=8, bays=(5, 3), levels=4),
}


def get_preset(name: str, **overrides) -> ScenePreset:
    """A preset by name, with fields overridden.

    Raises
    ------
    ParameterError
        Unknown preset name.
    """
    try:
        preset = PRESETS[name]
    except KeyError:
        raise ParameterError(f"preset {name!r} does not exist (choose {', '.join(PRESETS)})") from None
    return replace(preset, **overrides) if overrides else preset
