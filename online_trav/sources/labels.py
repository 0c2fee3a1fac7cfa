"""Class-id masks to traversability ground truth (1 traversable, 0 not, 255 ignore)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from online_trav.frames import IGNORE


def traversability_mask(
    classes: np.ndarray,
    traversable: Iterable[int],
    ignore: Iterable[int] = (),
    non_traversable: Iterable[int] | None = None,
) -> np.ndarray:
    """Map class ids to mask codes.

    With ``non_traversable`` given, classes in neither list are ignored (RELLIS-3D's rule);
    without it, every class that is not traversable or ignored counts as non-traversable
    (CamVid's rule).
    """
    lut = np.full(256, IGNORE if non_traversable is not None else 0, dtype=np.uint8)
    if non_traversable is not None:
        lut[list(non_traversable)] = 0
    lut[list(ignore)] = IGNORE
    lut[list(traversable)] = 1
    return lut[classes]
