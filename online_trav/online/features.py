"""Cached encoder features: what the fast path of online learning trains the heads on.

The predictor computes the encoder features f of every frame it scores; once the frame is
labeled, they go into the replay memory beside it, in float16 at the feature grid with the
PU label reduced to the same grid (one code per cell, as the losses take it), tagged with
the number of encoder steps of the model that made them.
"""

from __future__ import annotations

import numpy as np
import torch

from online_trav.model.loss import cell_labels
from replay import Derived

FEATURES = "features"
CELLS = "cells"


def grid_cells(mask: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """A mask at the working size (PU or ground-truth codes) as one code per feature cell."""
    return cell_labels(torch.from_numpy(mask)[None], tuple(grid))[0].numpy().astype(np.uint8)


def feature_record(features: np.ndarray, mask: np.ndarray, encoder_steps: int) -> Derived:
    """features: d x h x w (any float dtype); mask: the frame's PU mask at the working size."""
    cells = grid_cells(mask, features.shape[-2:])
    return Derived({FEATURES: features.astype(np.float16), CELLS: cells}, encoder_steps)


def relabel(record: Derived, mask: np.ndarray) -> Derived:
    """The same features (and encoder version) with the cell labels of a new PU mask: a
    frame whose provisional label the full one replaced keeps its cached features."""
    cells = grid_cells(mask, record.arrays[FEATURES].shape[-2:])
    return Derived({**record.arrays, CELLS: cells}, record.version, frame_id=record.frame_id)


def feature_batch(records: list[Derived]) -> tuple[torch.Tensor, torch.Tensor]:
    """(B x d x h x w float32 features, B x h x w cell labels) of the records that share the
    first record's grid (frames of one source all do)."""
    shape = records[0].arrays[FEATURES].shape
    same = [r for r in records if r.arrays[FEATURES].shape == shape]
    features = torch.from_numpy(np.stack([r.arrays[FEATURES] for r in same])).float()
    cells = torch.from_numpy(np.stack([r.arrays[CELLS] for r in same]).astype(np.int64))
    return features, cells
