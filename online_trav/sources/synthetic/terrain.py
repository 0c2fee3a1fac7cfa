"""Ground: height and material as pure functions of position.

The trail is graded into the hills (cut and fill over ``bank_m``, which leaves steep banks
where the hills are steep); beside it lie patches of grass (traversable) and rough ground
(tall grass and brush, water, rock fields), denser in the shoulder band right next to the
trail so that non-traversable ground appears at the same image rows as the trail.

The material follows from three smooth fields (lateral offset from the trail, a cover
noise, and the kind of rough ground) by ``classify``, so renderers can interpolate the
fields and get smooth material borders from a coarse raster.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from online_trav.config import SyntheticConfig
from online_trav.sources.synthetic import materials as mat
from online_trav.sources.synthetic.noise import fbm, smoothstep, value_noise
from online_trav.sources.synthetic.trail import Trail

ROUGH_KINDS = np.array([mat.ID["water"], mat.ID["rocks"], mat.ID["tall_grass"]], dtype=np.uint8)


@dataclass
class GroundFields:
    """Smooth fields that decide the ground material (see ``Terrain.classify``)."""

    lateral: np.ndarray
    """Signed offset from the trail's centreline (m, left +)."""
    cover: np.ndarray
    """Roughness noise; above ``ground.rough_threshold`` the ground is rough."""
    kind: np.ndarray
    """Index into ROUGH_KINDS of the rough ground here."""
    surface: np.ndarray
    """Material id of the trail surface here (see ``surfaces.SurfacePlan``)."""


class Terrain:
    """Height and ground material of the world; ``surface_at(s)`` gives the trail's
    material id by arc length (stretches of each condition's trail materials), ``openness(s)``
    where the rough ground gives way to an open meadow (0: none, 1: all grass)."""

    def __init__(
        self,
        cfg: SyntheticConfig,
        trail: Trail,
        seed: int,
        surface_at: Callable[[np.ndarray], np.ndarray],
        openness: Callable[[np.ndarray], np.ndarray],
    ) -> None:
        self.cfg = cfg
        self.trail = trail
        self.seed = seed
        self.surface_at = surface_at
        self.openness = openness
        g = cfg.ground
        self.reach = cfg.trail.half_width_m + max(cfg.trail.bank_m, g.shoulder_m)
        trail.set_grade(self._hills(trail.xy[:, 0], trail.xy[:, 1]))

    def _hills(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        t = self.cfg.terrain
        hills = fbm(x, y, t.hill_wavelength_m, t.octaves, self.seed + 11)
        bumps = value_noise(x, y, t.bump_wavelength_m, self.seed + 13)
        return 2 * t.hill_m * (hills - 0.5) + 2 * t.bump_m * (bumps - 0.5)

    def fields(self, xy: np.ndarray) -> tuple[GroundFields, np.ndarray]:
        """Material fields of each (x, y) row, and the trail grade height nearest to it."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        x, y = xy[:, 0], xy[:, 1]
        g = self.cfg.ground
        hw = self.cfg.trail.half_width_m
        q = self.trail.query(xy, reach=self.reach)
        shoulder = 1.0 - smoothstep(hw, hw + g.shoulder_m, np.abs(q.lateral))
        cover = fbm(x, y, g.patch_wavelength_m, 2, self.seed + 17) + g.shoulder_bias * shoulder
        cover *= 1.0 - self.openness(q.s)
        u = value_noise(x, y, g.kind_wavelength_m, self.seed + 19)
        kind = (u >= g.water_share).astype(np.uint8) + (u >= g.water_share + g.rocks_share)
        fields = GroundFields(q.lateral, cover, kind, self.surface_at(q.s))
        return fields, self.trail.grade_at(q.s)

    def classify(self, f: GroundFields) -> np.ndarray:
        """Material id from the fields: trail surface, else rough kind, else grass."""
        hw = self.cfg.trail.half_width_m
        rough = f.cover > self.cfg.ground.rough_threshold + self.cfg.ground.patch_edge / 2
        out = np.where(rough, ROUGH_KINDS[f.kind], np.uint8(mat.ID["grass"]))
        return np.where(np.abs(f.lateral) <= hw, f.surface, out).astype(np.uint8)

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Ground height of each (x, y) row: graded trail blended into the natural ground."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        f, grade = self.fields(xy)
        g = self.cfg.ground
        hw = self.cfg.trail.half_width_m
        d = np.abs(f.lateral)
        rough = smoothstep(g.rough_threshold, g.rough_threshold + g.patch_edge, f.cover)
        rough *= d > hw
        relief = value_noise(xy[:, 0], xy[:, 1], g.rock_wavelength_m, self.seed + 23)
        offset = np.choose(f.kind, [-g.water_depth_m, g.rock_roughness_m * relief, g.tall_grass_m])
        natural = self._hills(xy[:, 0], xy[:, 1]) + rough * offset
        on_trail = 1.0 - smoothstep(hw, hw + self.cfg.trail.bank_m, d)
        return on_trail * grade + (1.0 - on_trail) * natural
