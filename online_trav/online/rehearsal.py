"""Rehearsal: an offline label set in the replay memory of a warm start, so that head steps
keep seeing the frames the model was trained on beside the stream's.

Fine-tuned on the stream's recent frames alone, a warm-started branch drifts from what it
knew (issue 36: the known condition's tail lost 0.016 to 0.03 AUROC). Stored first, the
label set's frames are a uniform part of every batch's older half while the reservoir
holds them, and give way to the stream's as it grows past the memory's capacity.
"""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from online_trav.config import ModelConfig
from online_trav.labelset import LabelSet
from online_trav.model.preprocess import to_working_size
from replay import ReplayItem, ReplayMemory

SEQUENCE = "rehearsal"
"""The sequence name the rehearsed frames are stored under: never a source's."""


def rehearse(replay: ReplayMemory, root: str | Path, model: ModelConfig) -> int:
    """Store every labeled frame of the label set at ``root`` in ``replay``, at the model's
    working size; returns how many the memory kept."""
    labels = LabelSet(root)
    kept = 0
    for i in tqdm(range(len(labels)), desc="rehearsal frames", unit="frame", leave=False):
        frame = labels.frame(i)
        image, mask = to_working_size(
            frame.image, labels.label(i), model.image_height, model.output_stride
        )
        stored = replay.insert(
            ReplayItem(
                image=image,
                mask=mask,
                time=frame.time,
                sequence=SEQUENCE,
                condition=frame.condition,
                frame_index=frame.index,
            )
        )
        kept += stored is not None
    return kept
