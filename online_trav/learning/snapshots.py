"""Versioned model snapshots: how the trainer hands weights to the predictor without either
waiting for the other (one lock, held only to swap a reference)."""

from __future__ import annotations

import copy
import threading
from dataclasses import dataclass

import torch

from online_trav.learning.device import synchronize
from online_trav.model.inference import fold_batchnorm


@dataclass(frozen=True)
class SnapshotInfo:
    """Which training made a published model: its version, and how many head (fast) and
    encoder (slow) steps it holds. Cached features are tagged with ``encoder_steps``."""

    version: int = 0
    head_steps: int = 0
    encoder_steps: int = 0


class SnapshotBoard:
    """Holds the newest published model, ready to score.

    The publisher builds the inference copy (eval mode, no gradients, channels-last), so the
    predictor only swaps a reference: loading a state dict in the foreground cost up to 27 ms
    on the frames where a new version arrived, and put it in the latency's 95th percentile.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._info = SnapshotInfo()
        self._model: torch.nn.Module | None = None

    def publish(self, model: torch.nn.Module, info: SnapshotInfo) -> None:
        """Post a copy of the model (so later steps do not change it), BatchNorms folded into
        their convolutions; about 70 ms of the publisher's time for the default model."""
        snapshot = copy.deepcopy(model)
        for p in snapshot.parameters():
            p.grad = None
        # channels-last runs the convolutions about 15% faster on CPU (1 thread, 192 x 512
        # frame: 147 -> 127 ms)
        snapshot = fold_batchnorm(snapshot.eval()).requires_grad_(False)
        snapshot = snapshot.to(memory_format=torch.channels_last)
        # copied on the publisher's device (and stream): complete before anyone scores
        synchronize(next(snapshot.parameters()).device)
        with self._lock:
            self._model, self._info = snapshot, info

    def newest(self, than: int) -> tuple[SnapshotInfo | None, torch.nn.Module | None]:
        """(info, model) when a snapshot newer than version ``than`` exists, else
        (None, None). The model is shared: score with it, never train or modify it."""
        with self._lock:
            if self._model is None or self._info.version <= than:
                return None, None
            return self._info, self._model

    @property
    def version(self) -> int:
        return self.info.version

    @property
    def info(self) -> SnapshotInfo:
        with self._lock:
            return self._info
