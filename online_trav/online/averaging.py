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
from collections.abc import Callable

import torch


class WeightAverage:
    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        self.decay = decay
        self.model = copy.deepcopy(model).requires_grad_(False)
        self.updates = 0
        self.counts: dict[str, int] = {}

    def update(
        self,
        model: torch.nn.Module,
        part: str = "all",
        selects: Callable[[str], bool] | None = None,
    ) -> None:
        """Fold in the trainer's weights after a step. The decay warms up as
        (1 + n) / (10 + n), so the first steps are not held back by the initial weights;
        buffers (BatchNorm statistics) are the trainer's own.

        ``selects`` (a test on parameter and buffer names) folds in only the ``part`` a step
        changed: a head step must not move the averaged encoder, or every cached feature
        would go stale after every head step. Each part keeps its own warm-up count."""
        self.counts[part] = self.counts.get(part, 0) + 1
        self.updates += 1
        n = self.counts[part]
        decay = min(self.decay, (1 + n) / (10 + n))
        chosen = selects or (lambda _name: True)
        with torch.no_grad():
            trainer = dict(model.named_parameters())
            for name, avg in self.model.named_parameters():
                if chosen(name):
                    avg.lerp_(trainer[name], 1.0 - decay)
            trainer_buffers = dict(model.named_buffers())
            for name, avg in self.model.named_buffers():
                if chosen(name):
                    avg.copy_(trainer_buffers[name])

    def state_dict(self) -> dict:
        return {"updates": self.updates, "counts": self.counts, "model": self.model.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.updates = int(state["updates"])
        self.counts = {k: int(v) for k, v in state.get("counts", {"all": self.updates}).items()}
        self.model.load_state_dict(state["model"])
