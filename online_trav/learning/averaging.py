"""Exponential moving average of the online trainer's weights: what the predictor scores
with and what the online checkpoint offers for evaluation.

Offline training ends on a decayed learning rate; online training has no end to decay
towards, so each step's weights carry the last Adam steps' noise. The average smooths it
without touching the training itself. ``synthetic:unpaved,snowy,night@300``, lockstep 1,
the same 793 steps: prequential AUROC over the last 100 frames of each segment went from
0.811 / 0.839 / 0.812 with the trainer's own weights to 0.841 / 0.848 / 0.838 with the
average (decay 0.95).
"""

from __future__ import annotations

import copy

import torch


class WeightAverage:
    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        self.decay = decay
        self.model = copy.deepcopy(model).requires_grad_(False)
        self.updates = 0

    def update(self, model: torch.nn.Module) -> None:
        """Fold in the trainer's weights after a step. The decay warms up as
        (1 + n) / (10 + n), so the first steps are not held back by the initial weights;
        buffers (BatchNorm statistics) are the trainer's own."""
        self.updates += 1
        decay = min(self.decay, (1 + self.updates) / (10 + self.updates))
        with torch.no_grad():
            for avg, p in zip(self.model.parameters(), model.parameters(), strict=True):
                avg.lerp_(p, 1.0 - decay)
            for avg, b in zip(self.model.buffers(), model.buffers(), strict=True):
                avg.copy_(b)

    def state_dict(self) -> dict:
        return {"updates": self.updates, "model": self.model.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.updates = int(state["updates"])
        self.model.load_state_dict(state["model"])
