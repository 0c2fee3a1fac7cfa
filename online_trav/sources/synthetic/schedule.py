"""The spec's target: which preset holds for each frame of one continuous route.

``unpaved,snowy,night@300`` drives 300 frames in each condition, in that order; without
``@N`` every preset gets ``synthetic.frames`` frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from online_trav.config import SyntheticConfig
from online_trav.sources.base import SourceError


@dataclass(frozen=True)
class Schedule:
    presets: tuple[str, ...]
    segment: int
    seed: int

    @property
    def length(self) -> int:
        return self.segment * len(self.presets)

    def condition(self, index: int) -> str:
        """Preset of frame ``index``."""
        return self.presets[min(max(index, 0) // self.segment, len(self.presets) - 1)]

    def condition_index(self, frames: np.ndarray) -> np.ndarray:
        """Preset index of (fractional) frame positions; before the start and after the end
        the first and last condition continue."""
        k = np.floor(np.asarray(frames, dtype=np.float64) / self.segment).astype(np.int64)
        return np.clip(k, 0, len(self.presets) - 1)


def parse_schedule(target: str, params: dict[str, str], cfg: SyntheticConfig) -> Schedule:
    """Schedule from ``PRESET[,PRESET...][@N]`` and the ``?seed=S`` parameter."""
    names, at, count = target.partition("@")
    presets = tuple(n.strip() for n in names.split(",") if n.strip())
    if not presets:
        raise SourceError(f"synthetic:{target}: no preset named; expected {', '.join(cfg.presets)}")
    unknown = [p for p in presets if p not in cfg.presets]
    if unknown:
        raise SourceError(
            f"synthetic:{target}: unknown preset {', '.join(unknown)};"
            f" expected one of {', '.join(cfg.presets)}"
        )
    segment = cfg.frames
    if at:
        try:
            segment = int(count)
        except ValueError:
            raise SourceError(f"synthetic:{target}: @{count} is not a frame count") from None
        if segment <= 0:
            raise SourceError(f"synthetic:{target}: @{count} must be a positive frame count")
    seed = cfg.seed
    if "seed" in params:
        try:
            seed = int(params["seed"])
        except ValueError:
            raise SourceError(
                f"synthetic:{target}: seed={params['seed']!r} is not an integer"
            ) from None
        if seed < 0:
            raise SourceError(f"synthetic:{target}: seed={seed} must not be negative")
    return Schedule(presets, segment, seed)
