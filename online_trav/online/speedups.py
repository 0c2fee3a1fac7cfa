"""Two ways the online trainer gets more steps out of a CPU: fused Adam, and the heads' flow
traced once per batch shape."""

from __future__ import annotations

import warnings

import torch


def adam(params: list, lr: float) -> torch.optim.Adam:
    """Adam (``params``: parameters or torch's parameter groups), fused where this torch has
    it: on the CPU since torch 2.4, a step of the heads' 1M parameters took 1.2 ms against
    4.2."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except RuntimeError:
        return torch.optim.Adam(params, lr=lr)


class TracedFlow:
    """The flow traced for each batch shape, sharing the flow's weights: a traced call takes
    the GIL once where the eager flow takes it back after every operator. Beside two busy
    Python threads an eager flow step (forward and backward) took 4.7 s and a traced one
    0.36 s; alone both 0.105 s."""

    def __init__(self, flow: torch.nn.Module) -> None:
        self.flow = flow
        self._traced: dict[tuple[int, ...], torch.jit.ScriptModule] = {}

    def __call__(self, features: torch.Tensor) -> torch.jit.ScriptModule:
        """The traced flow for this batch's shape (traced on first use)."""
        shape = tuple(features.shape)
        if shape not in self._traced:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                warnings.simplefilter("ignore", DeprecationWarning)  # as the predictor's
                self._traced[shape] = torch.jit.trace(self.flow, features, check_trace=False)
        return self._traced[shape]
