"""Material ids shared by the world, the renderers and the ground-truth rule."""

from __future__ import annotations

import numpy as np

from online_trav.config import SyntheticConfig
from online_trav.sources.base import SourceError

GROUND = ("dirt", "asphalt", "grass", "tall_grass", "water", "rocks", "mud")
ROAD = ("dirt", "asphalt", "grass")
"""Ground materials a trail can be made of (``synthetic.presets.*.surfaces``)."""
OBJECTS = ("bark", "foliage", "stone", "bush", "metal", "wood", "car", "concrete")
NAMES = GROUND + OBJECTS
ID = {name: i for i, name in enumerate(NAMES)}
SKY = 255
"""Material code of a ray that hit nothing."""
AIR = 254
"""Material code of a LiDAR return from falling snow or rain."""


def check(cfg: SyntheticConfig) -> None:
    """Every material is configured and every traversable name is a ground material."""
    missing = [n for n in NAMES if n not in cfg.materials]
    if missing:
        raise SourceError(f"synthetic.materials lacks {', '.join(missing)}")
    for preset, p in cfg.presets.items():
        bad = [n for n in p.palette if n not in ID]
        if bad:
            raise SourceError(f"synthetic.presets.{preset}.palette: unknown material {bad}")
        untraversable = [n for n in p.surfaces if n not in cfg.traversable]
        if untraversable:
            raise SourceError(
                f"synthetic.presets.{preset}.surfaces: {untraversable} are not in"
                " synthetic.traversable; the vehicle drives on its trail"
            )
    bad = [n for n in cfg.traversable if n not in GROUND]
    if bad:
        raise SourceError(f"synthetic.traversable: {bad} are not ground materials {GROUND}")


def table(cfg: SyntheticConfig, field: str) -> np.ndarray:
    """Per-material array of one numeric field of the material configs, indexed by id."""
    return np.array([getattr(cfg.materials[n], field) for n in NAMES], dtype=np.float64)


def traversable_table(cfg: SyntheticConfig) -> np.ndarray:
    """Boolean per material id (256 long so that SKY and AIR index it too)."""
    out = np.zeros(256, dtype=bool)
    for name in cfg.traversable:
        out[ID[name]] = True
    return out
