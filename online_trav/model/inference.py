"""The predictor's copy of the model, made faster at each snapshot: BatchNorms folded, and
the encoder and flow run as one traced graph.

In eval mode a BatchNorm is a fixed per-channel affine map, so it folds into the
convolution before it: one op instead of two, the same scores to float rounding
(1e-7). On one CPU thread, 192 x 512 frames, the default model scored in 0.84 of the time
(interleaved medians of 15, loaded machine).
"""

from __future__ import annotations

import copy
import itertools
import threading
import warnings

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

_NUMBERED = ("1", "2", "3")
"""ResNet names its pairs conv1/bn1, conv2/bn2, conv3/bn3 (stem and blocks)."""


def fold_batchnorm(model: nn.Module) -> nn.Module:
    """In place, for a model in eval mode that is never trained again: every Conv2d that a
    BatchNorm2d directly follows (a named pair, or neighbours in a Sequential) absorbs it,
    and the BatchNorm becomes an Identity. Returns the model."""
    if model.training:
        raise ValueError("fold_batchnorm needs a model in eval mode (it bakes in the statistics)")
    for module in model.modules():
        for i in _NUMBERED:
            conv, bn = getattr(module, f"conv{i}", None), getattr(module, f"bn{i}", None)
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                setattr(module, f"conv{i}", fuse_conv_bn_eval(conv, bn))
                setattr(module, f"bn{i}", nn.Identity())
        if isinstance(module, nn.Sequential):
            for j in range(len(module) - 1):
                conv, bn = module[j], module[j + 1]
                if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                    module[j] = fuse_conv_bn_eval(conv, bn)
                    module[j + 1] = nn.Identity()
    return model


class _Cells(nn.Module):
    """Normalised images -> (flow vectors z, encoder features f): the part of scoring with
    fixed control flow, so one traced graph can run it."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.backbone, self.encoder, self.flow = model.backbone, model.encoder, model.flow

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.encoder(self.backbone(x))
        return self.flow(features)[0], features


class TracedCells:
    """A TorchScript trace of a model's encoder and flow, whose weights can be replaced.

    Why: the predictor shares its process with the trainer, the bookkeeping thread and the
    reader, and an eager forward takes the GIL back after each of its ~150 operators. Beside
    a thread running plain Python, one eager score of the default model took 1476 ms against
    61 ms alone; the trace, which holds the GIL once per call, took 68 against 45 (one
    thread). Tracing costs about 0.7 s and the profiling executor's first two runs 0.4 s
    more, so a graph is traced once per stream and later snapshots only copy their weights
    into it (about 10 ms). ``lock`` is held while it scores or loads.
    """

    def __init__(self, model: nn.Module, sample: torch.Tensor) -> None:
        # a copy: the trace would otherwise share its tensors with the snapshot's, and the
        # next ``load`` would change a model that may be scoring. Not made in inference
        # mode, whose tensors cannot be loaded into later.
        with torch.no_grad(), warnings.catch_warnings():
            # deprecated in favour of torch.compile, which needs a compiler at run time and
            # minutes on 2 cores; torch < 2.14 (the pin) still has it
            warnings.simplefilter("ignore", DeprecationWarning)
            self.graph = torch.jit.trace(copy.deepcopy(_Cells(model)), sample, check_trace=False)
        with torch.inference_mode():  # the mode the predictor scores in
            for _ in range(WARM_UP_RUNS):
                self.graph(sample)
        self.lock = threading.Lock()

    def copy(self) -> TracedCells:
        """A second graph with its own weights (deep-copied, already warm)."""
        twin = object.__new__(TracedCells)
        twin.graph, twin.lock = copy.deepcopy(self.graph), threading.Lock()
        return twin

    @torch.no_grad()
    def load(self, model: nn.Module) -> None:
        """Take over the weights of ``model``, a snapshot of the same structure; hold
        ``lock``."""
        source = _tensors(_Cells(model))
        for name, tensor in _tensors(self.graph).items():
            tensor.copy_(source[name])

    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.graph(x)


WARM_UP_RUNS = 3
"""Runs after tracing: the profiling executor optimises the graph in the first two (3 to 6
times a plain run's time), so they happen in the tracer's time, not a frame's."""


def _tensors(module: nn.Module) -> dict[str, torch.Tensor]:
    """Every parameter and buffer by name, non-persistent buffers (the flow's
    permutations) included."""
    return dict(itertools.chain(module.named_parameters(), module.named_buffers()))
