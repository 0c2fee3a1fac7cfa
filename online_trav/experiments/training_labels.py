"""The labels a model learned from, found from where it was trained: the input of the
label-position prior (how often each pixel is a positive in those labels).

A label set's ``labels/``; a stream run's replay memory (its stored labels, provisional
ones included, as the trainer drew them); or an offline run, whose ``summary.json`` names
its label set (the ground truth of it for a supervised run: 1 is traversable there).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from online_trav.files import read_json
from online_trav.labelset import LabelSet
from online_trav.online.run_folder import REPLAY_NAME


def label_masks_of(where: str | Path) -> Iterator[np.ndarray]:
    """The PU masks stored in a label set or stream run folder, or those of the training
    run a checkpoint lies in; ValueError naming the path where none can be found."""
    path = Path(where)
    folder = path if path.is_dir() else path.parent
    if (folder / "labels").is_dir():
        labels = LabelSet(folder)
        return (labels.label(i) for i in range(len(labels)))
    if (folder / REPLAY_NAME).is_file():
        return _replay_masks(folder / REPLAY_NAME)
    summary = read_json(folder / "summary.json") if (folder / "summary.json").is_file() else {}
    if summary.get("labels") and summary.get("supervised"):
        labels = LabelSet(summary["labels"])  # the bound learned from the ground truth
        return (m for m in (labels.gt(i) for i in range(len(labels))) if m is not None)
    if summary.get("labels"):
        return label_masks_of(summary["labels"])
    raise ValueError(
        f"{path}: no training labels found (a label set with labels/, a stream run with"
        f" {REPLAY_NAME}, or a run whose summary.json names its labels)"
    )


def training_label_masks(checkpoint: str | Path) -> Iterator[np.ndarray] | None:
    """``label_masks_of`` the checkpoint's training run, or None where it names none."""
    try:
        return label_masks_of(checkpoint)
    except (ValueError, FileNotFoundError):
        return None


def _replay_masks(path: Path) -> Iterator[np.ndarray]:
    from replay.memory import ReplayMemory

    with ReplayMemory(path) as memory:
        ids = memory.ids()
        for start in range(0, len(ids), 32):  # a few frames at a time: images are large
            chunk = ids[start : start + 32]
            items = memory.items(chunk)
            yield from (items[i].mask for i in chunk if i in items)
