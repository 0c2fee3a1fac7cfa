"""What the trail is made of along the route: stretches of each of the condition's trail
materials in turn (dirt and a short-grass two-track, asphalt and lawn).

The vehicle learns only the ground it drives on. A route on dirt alone left grass, a quarter
of the traversable ground truth, out of every label: a perfect trail detector scored AUROC
0.875 there. Stretch lengths and the material the route opens with come from the seed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from online_trav.config import SynthTrailConfig


class SurfacePlan:
    """Material id of the trail surface at arc lengths ``s``."""

    def __init__(
        self,
        cfg: SynthTrailConfig,
        surfaces: list[list[int]],
        condition_at: Callable[[np.ndarray], np.ndarray],
        s_range: tuple[float, float],
        seed: int,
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

    def stretch(self, s: np.ndarray) -> np.ndarray:
        """Index of the stretch each arc length lies in."""
        return np.searchsorted(self.ends, np.asarray(s, dtype=np.float64), side="right")

    def __call__(self, s: np.ndarray) -> np.ndarray:
        condition = self.condition_at(s)
        turn = (self.stretch(s) + self.phase) % self.counts[condition]
        return self.table[condition, turn]
