"""Training steps that cannot leave non-finite weights behind.

With ``online.lr=1e999`` a stream ended with 91 of its checkpoint's 170 averaged tensors
not finite, scored at chance and said nothing. A guarded step keeps a copy of what it may
change (weights and BatchNorm statistics) and takes the optimiser step only while the loss
and every gradient are finite; weights that the step itself made non-finite are put back.
So are weights that a step moved by more than ``max_ratio`` times their norm (plus 1):
with ``online.lr=1e30`` the first step's weights were finite, about 1e30, and scored NaN.
A skipped step is counted, and after ``limit`` of them in a row the trainer stops: the
settings are wrong, not one batch.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import torch

Kept = list[tuple[torch.Tensor, torch.Tensor]]  # (tensor, its copy before the step)


def _all_finite(tensors: Iterable[torch.Tensor]) -> bool:
    """Whether every element is finite, from one norm per tensor (a NaN or an infinity makes
    the norm so; so do finite values past about 1e19, which no sane step has): a tenth of
    the time of an elementwise test, which took 8 ms of a 160 ms head step."""
    tensors = [t.detach() for t in tensors]
    if not tensors:
        return True
    return bool(torch.isfinite(torch.stack(torch._foreach_norm(tensors))).all())


class FiniteSteps:
    """The guard, and its counts of skipped steps."""

    def __init__(self, limit: int, max_ratio: float) -> None:
        self.limit = limit
        self.max_ratio = max_ratio
        self.skipped = 0
        self.in_a_row = 0

    @property
    def exhausted(self) -> bool:
        """``limit`` steps in a row were skipped: learning must stop."""
        return self.in_a_row >= self.limit

    @staticmethod
    def keep(module: torch.nn.Module, selects: Callable[[str], bool] | None = None) -> Kept:
        """Copies of what a step of ``module`` may change (the tensors ``selects`` names,
        default all), taken before its forward pass: BatchNorm statistics move there."""
        named = (*module.named_parameters(), *module.named_buffers())
        return [
            (t, t.detach().clone())
            for name, t in named
            if (selects is None or selects(name)) and t.is_floating_point()
        ]

    def _moderate(self, kept: Kept) -> bool:
        """No trained weight moved by more than ``max_ratio`` (its norm before + 1); the
        buffers (BatchNorm statistics, the readout bank) may."""
        pairs = [(t, b) for t, b in kept if t.requires_grad]
        if not pairs:
            return True
        with torch.no_grad():
            after, before = [t.detach() for t, _ in pairs], [b for _, b in pairs]
            moved = torch.stack(torch._foreach_norm(torch._foreach_sub(after, before)))
            scale = torch.stack(torch._foreach_norm(before)) + 1.0
            return bool((moved <= self.max_ratio * scale).all())

    def step(self, loss: torch.Tensor, optimizers: list[torch.optim.Optimizer], kept: Kept) -> bool:
        """After ``loss.backward()``: step the optimisers if the loss and the gradients are
        finite and the stepped weights stay finite and near; otherwise put the kept tensors
        back. Returns whether the step was taken."""
        tensors = [t for t, _ in kept]
        grads = [t.grad for t in tensors if t.grad is not None]
        stepped = bool(torch.isfinite(loss.detach())) and _all_finite(grads)
        if stepped:
            for optimizer in optimizers:
                optimizer.step()
            stepped = _all_finite(tensors) and self._moderate(kept)
        if not stepped:
            with torch.no_grad():
                for tensor, before in kept:
                    tensor.copy_(before)
        self.skipped += not stepped
        self.in_a_row = 0 if stepped else self.in_a_row + 1
        return stepped
