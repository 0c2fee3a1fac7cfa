"""Versioned model snapshots: how the trainer hands weights to the predictor without either
waiting for the other (one lock, held only to swap a reference)."""

from __future__ import annotations

import copy
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import get_args

import torch

from online_trav.config.online import PredictorRuntime
from online_trav.learning.device import synchronize
from online_trav.model.inference import TracedCells, fold_batchnorm
from online_trav.model.onnx_branch import OnnxBranch

RUNTIMES = get_args(PredictorRuntime)


@dataclass(frozen=True)
class SnapshotInfo:
    """Which training made a published model: its version, and how many head (fast) and
    encoder (slow) steps it holds. Cached features are tagged with ``encoder_steps``."""

    version: int = 0
    head_steps: int = 0
    encoder_steps: int = 0


@dataclass(frozen=True)
class Snapshot:
    """A published model ready to score, the traced graph holding its encoder and flow
    weights (None before the board is traced, and for the baselines), and its local branch
    on ONNX Runtime (where the board's runtime is that and the score is the branch's alone)."""

    info: SnapshotInfo
    model: torch.nn.Module
    cells: TracedCells | None = None
    branch: OnnxBranch | None = None


class SnapshotBoard:
    """Holds the newest published model, ready to score.

    The publisher builds the inference copy (eval mode, no gradients, BatchNorms folded,
    channels-last), so the predictor only swaps a reference: loading a state dict in the
    foreground cost up to 27 ms on the frames where a new version arrived, and put it in the
    latency's 95th percentile. Once ``trace`` has been called, the board also keeps two
    traced graphs of the encoder and flow: each publish copies its weights into the one that
    is not posted (waiting, at most, for a score still running on it), then posts it.
    ``runtime`` "onnxruntime": each snapshot whose score is the local branch's alone, on a
    CPU, also gets the branch as an ``OnnxBranch`` of ``threads`` threads (about a
    millisecond of the publisher's time), which the predictor scores with.
    """

    def __init__(self, runtime: str = "torch", threads: int = 1) -> None:
        if runtime not in RUNTIMES:
            raise ValueError(f"unknown predictor runtime {runtime!r}: one of {RUNTIMES}")
        self.runtime, self.threads = runtime, threads
        self._lock = threading.Lock()  # held only to swap or read the posted snapshot
        self._publishing = threading.Lock()  # one publish at a time, never beside a trace's end
        self._posted: Snapshot | None = None
        self._graphs: tuple[TracedCells, ...] = ()

    def publish(
        self,
        model: torch.nn.Module,
        info: SnapshotInfo,
        changed: Callable[[str], bool] | None = None,
    ) -> None:
        """Post a copy of the model (so later steps do not change it), BatchNorms folded into
        their convolutions; about 75 ms of the publisher's time for the default model, and
        10 ms more to load a traced graph. ``changed``, a test on the names of the model's
        top-level parts, says which can differ from the posted snapshot's (after head steps:
        the heads): only those are copied and the rest are shared with it, about 14 ms
        (the flow 11, the branch 4)."""
        with self._lock:
            posted = self._posted.model if self._posted is not None else None
        if changed is None or posted is None:
            snapshot = _prepared(copy.deepcopy(model))
        else:
            snapshot = _with_parts_of(posted, model, changed)
        with self._publishing:
            self._post(snapshot, info)

    def _post(self, snapshot: torch.nn.Module, info: SnapshotInfo) -> None:
        cells = self._idle_graph()
        if cells is not None:
            with cells.lock:  # waits only while the predictor finishes a score on it
                cells.load(snapshot)
        # copied on the publisher's device (and stream): complete before anyone scores
        synchronize(next(snapshot.parameters()).device)
        branch = self._onnx_branch(snapshot)
        with self._lock:
            self._posted = Snapshot(info, snapshot, cells, branch)

    def _onnx_branch(self, model: torch.nn.Module) -> OnnxBranch | None:
        """The branch on ONNX Runtime where this board makes one for ``model``, else None."""
        local = getattr(model, "local", None)
        if self.runtime != "onnxruntime" or local is None or model.reads_cells:
            return None
        if next(local.parameters()).device.type != "cpu":
            return None
        return OnnxBranch(local, self.threads)

    def trace(self, sample: torch.Tensor) -> bool:
        """Trace the posted model's encoder and flow on a normalised input like ``sample``
        (about 1 s, once per stream; the predictor calls it before its first score).
        Returns whether the board now scores with traced graphs: the paper's method does;
        the baselines, whose scores need more than the flow, stay eager, and so does a
        score that is the local branch's alone."""
        with self._lock:
            posted = self._posted
        if posted is None:
            raise ValueError("the snapshot board has no model yet; publish one first")
        if self._graphs:
            return True
        if not posted.model.method.traceable or not posted.model.reads_cells:
            return False  # the branch alone is scored eagerly: a few convolutions
        first = TracedCells(posted.model, sample)
        graphs = (first, first.copy())
        with self._publishing:  # a snapshot posted while tracing is the one the graph takes
            first.load(self._posted.model)
            synchronize(sample.device)  # warm-up, copy and load done before either is used
            with self._lock:
                self._graphs = graphs
                self._posted = replace(self._posted, cells=first)
        return True

    @contextmanager
    def lease(self) -> Iterator[Snapshot]:
        """The newest snapshot to score with; its graph is not reloaded until the caller is
        done (the publisher loads the other one meanwhile)."""
        with self._lock:
            snapshot = self._posted
            if snapshot is None:
                raise ValueError("the snapshot board has no model yet; publish one first")
            if snapshot.cells is not None:  # never held by the publisher: it is posted
                snapshot.cells.lock.acquire()
        try:
            yield snapshot
        finally:
            if snapshot.cells is not None:
                snapshot.cells.lock.release()

    def newest(self, than: int) -> tuple[SnapshotInfo | None, torch.nn.Module | None]:
        """(info, model) when a snapshot newer than version ``than`` exists, else
        (None, None). The model is shared: score with it, never train or modify it."""
        with self._lock:
            if self._posted is None or self._posted.info.version <= than:
                return None, None
            return self._posted.info, self._posted.model

    def _idle_graph(self) -> TracedCells | None:
        """The traced graph the posted snapshot does not use (None before tracing)."""
        with self._lock:
            posted = self._posted.cells if self._posted is not None else None
            return next((g for g in self._graphs if g is not posted), None)

    @property
    def version(self) -> int:
        return self.info.version

    @property
    def info(self) -> SnapshotInfo:
        with self._lock:
            return self._posted.info if self._posted is not None else SnapshotInfo()


def _prepared(copied: torch.nn.Module) -> torch.nn.Module:
    """A copy made to score with: eval mode, no gradients, BatchNorms folded."""
    for p in copied.parameters():
        p.grad = None
    # channels-last runs the convolutions about 15% faster on CPU (1 thread, 192 x 512
    # frame: 147 -> 127 ms)
    copied = fold_batchnorm(copied.eval()).requires_grad_(False)
    return copied.to(memory_format=torch.channels_last)


def _with_parts_of(
    posted: torch.nn.Module, model: torch.nn.Module, changed: Callable[[str], bool]
) -> torch.nn.Module:
    """A new snapshot sharing the posted one's unchanged parts (read-only, so sharing is
    safe) and holding prepared copies of ``model``'s changed top-level parts."""
    if model._parameters or model._buffers:  # state outside the parts: copy it all
        return _prepared(copy.deepcopy(model))
    snapshot = copy.copy(posted)  # a new module object whose part table is its own
    snapshot.__dict__["_modules"] = dict(posted._modules)
    for name, part in model._modules.items():
        if changed(name):
            snapshot._modules[name] = None if part is None else _prepared(copy.deepcopy(part))
    return snapshot
