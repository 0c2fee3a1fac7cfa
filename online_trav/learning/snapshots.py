"""Versioned weight snapshots: how the trainer hands weights to the predictor without
either waiting for the other (one lock, held only to swap a reference)."""

from __future__ import annotations

import threading

import torch


class SnapshotBoard:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._version = 0
        self._state: dict[str, torch.Tensor] | None = None

    def publish(self, model: torch.nn.Module, version: int) -> None:
        """Copy the model's weights (so later steps do not change them) and post them."""
        state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        with self._lock:
            self._state, self._version = state, version

    def newest(self, than: int) -> tuple[int, dict[str, torch.Tensor] | None]:
        """(version, weights) when a snapshot newer than ``than`` exists, else (than, None)."""
        with self._lock:
            if self._state is None or self._version <= than:
                return than, None
            return self._version, self._state

    @property
    def version(self) -> int:
        with self._lock:
            return self._version
