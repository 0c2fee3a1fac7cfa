"""The mixed draw behind every sample: part of the batch from the newest frames, the rest
uniformly from all, so new conditions are learned quickly while old ones are rehearsed."""

from __future__ import annotations

import numpy as np


def mixed_draw(
    ids: list[int], n: int, rng: np.random.Generator, recent_ratio: float, recent_window: int
) -> list[int]:
    """``recent_ratio`` of n ids (with replacement) from the last ``recent_window`` of
    ``ids``, the rest from all of them; none from no ids."""
    if not ids or n < 1:
        return []
    n_recent = int(round(n * recent_ratio))
    picks = [int(i) for i in rng.choice(ids[-recent_window:], size=n_recent)]
    picks += [int(i) for i in rng.choice(ids, size=n - n_recent)]
    return picks
