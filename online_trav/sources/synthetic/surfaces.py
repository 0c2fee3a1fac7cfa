"""What the trail is made of along the route: stretches of each of the condition's trail
materials in turn (dirt and a short-grass two-track, asphalt and lawn).

The vehicle learns only the ground it drives on. A route on dirt alone left grass, a quarter
of the traversable ground truth, out of every label: a perfect trail detector scored AUROC
0.875 there. Stretch lengths and the material the route opens with come from the seed.

Where hazards are on (``synthetic.hazards``), a share of the stretches cross an open meadow:
the trail is short grass and so is the ground around it (``openness`` fades the rough
ground out there), so that the driven ground is the whole lower picture, not a band.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from online_trav.config import SynthTrailConfig
from online_trav.sources.synthetic.materials import ID

GRASS = ID["grass"]
_OPENNESS_STEP_M = 0.5
"""Sampling of the meadow fade along the trail."""


class SurfacePlan:
    """Material id of the trail surface at arc lengths ``s``."""

    def __init__(
        self,
        cfg: SynthTrailConfig,
        surfaces: list[list[int]],
        condition_at: Callable[[np.ndarray], np.ndarray],
        s_range: tuple[float, float],
        seed: int,
        meadow_share: float = 0.0,
        meadow_blend_m: float = 1.0,
    ) -> None:
        rng = np.random.default_rng(seed + 29)
        # the phase first: the stretches then begin alike whatever the route's length
        self.phase = int(rng.integers(0, 1 << 16))
        lo, hi = cfg.stretch_m
        count = int(np.ceil((s_range[1] - s_range[0]) / lo)) + 1
        self.ends = s_range[0] + np.cumsum(rng.uniform(lo, hi, count))
        width = max(len(m) for m in surfaces)
        self.counts = np.array([len(m) for m in surfaces])
        self.table = np.array([m + m[:1] * (width - len(m)) for m in surfaces], dtype=np.uint8)
        self.condition_at = condition_at
        # drawn from a stream of their own: without meadows the stretches stay as they were
        self.meadow = np.random.default_rng([seed, 31]).random(count + 1) < meadow_share
        step = _OPENNESS_STEP_M
        self._grid = np.arange(s_range[0], s_range[1] + step, step)
        width = max(int(round(meadow_blend_m / step)), 1)
        flags = self.meadow[self.stretch(self._grid)].astype(np.float64)
        padded = np.pad(flags, (width // 2, width - 1 - width // 2), mode="edge")
        self._open = np.convolve(padded, np.ones(width) / width, mode="valid")

    def stretch(self, s: np.ndarray) -> np.ndarray:
        """Index of the stretch each arc length lies in."""
        return np.searchsorted(self.ends, np.asarray(s, dtype=np.float64), side="right")

    def __call__(self, s: np.ndarray) -> np.ndarray:
        condition = self.condition_at(s)
        stretch = self.stretch(s)
        turn = (stretch + self.phase) % self.counts[condition]
        return np.where(self.meadow[stretch], np.uint8(GRASS), self.table[condition, turn])

    def openness(self, s: np.ndarray) -> np.ndarray:
        """1 inside a meadow stretch, 0 outside, fading over ``meadow_blend_m`` between."""
        return np.interp(np.asarray(s, dtype=np.float64), self._grid, self._open)
