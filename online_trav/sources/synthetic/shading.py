"""Colour of camera rays: textured materials, sun with shadows, sky light, headlights,
wet reflections, distance haze and a sky gradient. Linear RGB in [0, 1] until ``tonemap``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from online_trav.config import SyntheticConfig, SynthPresetConfig
from online_trav.sources.synthetic import materials as mat
from online_trav.sources.synthetic.noise import smoothstep, value_noise
from online_trav.sources.synthetic.world import Hits

_LARGE_SCALE = 8.0
"""The second texture octave is this many times coarser than the first."""
_SLANT = (0.5, 1.3)
"""Texture coordinates are x + a z and y + b z, so vertical faces are textured too."""


def sun_direction(preset: SynthPresetConfig) -> np.ndarray:
    """Unit vector toward the sun (sim frame, z up)."""
    el, az = np.radians(preset.sun_elevation_deg), np.radians(preset.sun_azimuth_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


class Look:
    """How one preset looks: its palette and lights."""

    def __init__(self, cfg: SyntheticConfig, preset: SynthPresetConfig, seed: int) -> None:
        self.cfg = cfg
        self.preset = preset
        self.seed = seed
        colors = {n: np.array(cfg.materials[n].color) for n in mat.NAMES}
        colors.update({n: np.array(c) for n, c in preset.palette.items()})
        self.albedo = np.array([colors[n] for n in mat.NAMES])
        self.contrast = mat.table(cfg, "texture_contrast")
        self.scale = mat.table(cfg, "texture_scale_m")
        self.specular = mat.table(cfg, "specular")
        self.sun = sun_direction(preset)
        # materials a trail can be made of: their wheel ruts are darker
        self.road = np.isin(np.arange(len(mat.NAMES)), [mat.ID[m] for m in mat.ROAD])

    def sky(self, dirs: np.ndarray) -> np.ndarray:
        p = self.preset
        up = np.sqrt(np.clip(dirs[:, 2], 0.0, 1.0))[:, None]
        return np.array(p.sky_horizon) * (1 - up) + np.array(p.sky_zenith) * up

    def shade(
        self,
        hits: Hits,
        dirs: np.ndarray,
        shadowed: Callable[[np.ndarray, np.ndarray], np.ndarray] | None,
        lamps: list[tuple[np.ndarray, np.ndarray]],
        track_half: float,
    ) -> np.ndarray:
        """Linear colour per ray. ``shadowed(points, normals)`` tests the sun's visibility;
        ``lamps`` are (position, unit axis) of headlights in the sim frame."""
        p = self.preset
        out = np.empty((len(dirs), 3))
        miss = ~hits.hit
        out[miss] = self.sky(dirs[miss])
        idx = np.flatnonzero(hits.hit)
        if len(idx) == 0:
            return out
        m = hits.material[idx]
        pts = hits.points[idx]
        n = hits.normal[idx]
        scale = self.scale[m]
        u = (pts[:, 0] + _SLANT[0] * pts[:, 2]) / scale
        v = (pts[:, 1] + _SLANT[1] * pts[:, 2]) / scale
        fine = value_noise(u, v, 1.0, self.seed + 31)
        coarse = value_noise(u, v, _LARGE_SCALE, self.seed + 37)
        tex = 1.0 + self.contrast[m] * (fine + coarse - 1.0)
        albedo = self.albedo[m] * tex[:, None]
        road = self.road[m]
        if road.any():
            lat = np.abs(hits.lateral[idx][road])
            rut = np.exp(-(((lat - track_half) / self.cfg.trail.rut_width_m) ** 2))
            albedo[road] *= (1.0 - self.cfg.trail.rut_darkening * rut)[:, None]
        ground = hits.ground[idx]
        albedo[ground] *= 1.0 - p.wetness

        light = p.ambient * (1.0 + n[:, 2]) / 2  # sky light: full facing up, none facing down
        if p.sun_intensity > 0:
            direct = np.clip(n @ self.sun, 0.0, None)
            lit = direct > 0
            if shadowed is not None and lit.any():
                sub = np.flatnonzero(lit)
                direct[sub[shadowed(pts[sub], n[sub])]] = 0.0
            light = light + p.sun_intensity * direct
        color = albedo * light[:, None]
        for pos, axis in lamps:
            to_lamp = pos - pts
            dist2 = np.einsum("ij,ij->i", to_lamp, to_lamp)
            lu = to_lamp / np.sqrt(dist2)[:, None]
            cone = smoothstep(np.cos(np.radians(self.cfg.headlights.cone_deg)), 1.0, -lu @ axis)
            irr = p.headlights * cone * np.clip(np.einsum("ij,ij->i", n, lu), 0, None) / dist2
            color += albedo * irr[:, None]
        reflect = self.specular[m] + p.wetness * ground * np.clip(n[:, 2], 0, 1)
        shiny = np.flatnonzero(reflect > 0)
        if len(shiny):
            d, ns = dirs[idx[shiny]], n[shiny]
            mirror = d - 2 * np.einsum("ij,ij->i", d, ns)[:, None] * ns
            color[shiny] += reflect[shiny, None] * self.sky(mirror)
        fog = (1.0 - np.exp(-hits.t[idx] / p.visibility_m))[:, None]
        out[idx] = color * (1 - fog) + np.array(p.haze) * fog
        return out


def tonemap(linear: np.ndarray, exposure: float, gamma: float) -> np.ndarray:
    """Linear colour to 8-bit sRGB-like values."""
    return (np.clip(linear * exposure, 0.0, 1.0) ** (1.0 / gamma) * 255.0 + 0.5).astype(np.uint8)
