"""Offline trainer: the model and losses of docs/design.md fed from a finished label set.

Adam with polynomial learning-rate decay; a checkpoint at the end of every epoch and when
the wall-clock budget runs out; resume from the checkpoint in the run folder. Under
``torchrun`` it trains with DistributedDataParallel (gloo on CPU, NCCL on GPUs), each
process taking ``train.batch_size`` images per step; only rank 0 writes.

    torchrun --nproc_per_node 2 -m online_trav.learning.offline --labels DIR --out RUN
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, RandomSampler
from tqdm import tqdm

from online_trav.config import Config, TrainConfig, for_labeler, load_config
from online_trav.labelset import LabelSetDataset
from online_trav.learning.checkpoint import init_weights, load_checkpoint, save_checkpoint
from online_trav.learning.step import SUPERVISED_TERMS, train_step
from online_trav.model import TravModel
from online_trav.model.loss import (
    cell_labels,
)
from online_trav.model.methods import method_of
from online_trav.model.preprocess import normalise
from online_trav.model.torch_model import evaluating

CHECKPOINT_NAME = "checkpoint.pt"


def _as_lists(batch: list) -> tuple[list, list]:
    """Collate without stacking: frames may differ in size until they are cropped."""
    return [b[0] for b in batch], [b[1] for b in batch]


def _setup_distributed() -> tuple[int, int, torch.device]:
    """(rank, world size, device) from torchrun's environment; a single process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    device = torch.device(f"cuda:{local}" if torch.cuda.is_available() else "cpu")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    rank = dist.get_rank() if dist.is_initialized() else 0
    return rank, world, device


def _any_rank(flag: bool, device: torch.device) -> bool:
    """True on every rank when it is true on any (so all ranks stop at the same step)."""
    if not dist.is_initialized():
        return flag
    t = torch.tensor([float(flag)], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item())


@torch.no_grad()
def remember_label_set(
    model: TravModel, data: LabelSetDataset, seed: int, device: torch.device
) -> None:
    """Fill the readout bank from the label set's frames as they are, in a shuffled order
    (first in, first out: the bank keeps a random share of the set, not its last frames).
    Augmented training views would fill it worse: on the 5-preset report model a bank of
    them read out at AUROC 0.777 against 0.887 from these frames (docs/design.md).
    One frame at a time, since a label set's frames need not share a size."""
    order = torch.randperm(len(data), generator=torch.Generator().manual_seed(seed)).tolist()
    with evaluating(model):
        for i in tqdm(order, desc="readout bank", unit="frame"):
            image, mask = data[i]
            x = normalise(image[None].to(device), model.cfg.pixel_mean, model.cfg.pixel_std)
            z = model.flow(model.encode(x))[0]
            model.remember(z, cell_labels(mask[None].to(device), tuple(z.shape[-2:])))


@dataclass
class _Run:
    """What the stages of one offline run share: the set, the model and its optimiser and
    schedule, the batches, where it writes, and how far it is (``epoch``, ``step``)."""

    config: Config
    supervised: bool
    data: LabelSetDataset
    terms: tuple[str, ...]
    model: TravModel
    optimizer: torch.optim.Optimizer
    gen: torch.Generator
    sampler: DistributedSampler | RandomSampler
    loader: DataLoader
    total_steps: int
    scheduler: torch.optim.lr_scheduler.LambdaLR
    ckpt_path: Path
    rank: int
    world: int
    device: torch.device
    epoch: int = 0
    step: int = 0

    def checkpoint(self) -> None:
        """Rank 0 writes the weights, optimiser, schedule and progress (the others wait)."""
        if self.rank == 0:
            save_checkpoint(
                self.ckpt_path, self.model.state_dict(), self.config, step=self.step,
                epoch=self.epoch, optimizer=self.optimizer.state_dict(),
                scheduler=self.scheduler.state_dict(), supervised=self.supervised,
            )


def _batches(
    data: LabelSetDataset, tc: TrainConfig, rank: int, world: int
) -> tuple[DistributedSampler | RandomSampler, DataLoader]:
    """The sampler (a rank's share of the set under torchrun) and its loader."""
    if world > 1:
        sampler = DistributedSampler(data, num_replicas=world, rank=rank, seed=tc.seed)
    else:
        sampler = RandomSampler(data, generator=torch.Generator().manual_seed(tc.seed))
    loader = DataLoader(
        data, batch_size=tc.batch_size, sampler=sampler, num_workers=tc.workers,
        collate_fn=_as_lists,
    )
    return sampler, loader


def _prepare(
    labels_dir: str | Path,
    config: Config,
    out_dir: str | Path,
    weights: dict[str, torch.Tensor] | None,
    supervised: bool,
) -> _Run:
    """The label set, the model (seeded alike on every rank), its optimiser, batches and
    learning-rate schedule, before any checkpoint is resumed."""
    tc = config.train
    rank, world, device = _setup_distributed()
    out_dir = Path(out_dir)
    torch.manual_seed(tc.seed)  # same initial weights on every rank
    data = LabelSetDataset(labels_dir, config.model, ground_truth=supervised)
    if not supervised:
        config = for_labeler(config, data.labels.labeler)
    if supervised and config.model.method != "ours":
        raise ValueError("--supervised trains the paper's network; leave model.method at ours")
    if supervised:  # the bound's score is its p, trained by cross-entropy on ground truth
        config = config.model_copy(
            update={"model": config.model.model_copy(update={"local_weight": 0.0})}
        )
    terms = SUPERVISED_TERMS if supervised else method_of(config.model.method).loss_terms
    model = TravModel(config.model)
    if weights is not None:
        model.load_state_dict(weights)
    model = model.to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    gen = torch.Generator().manual_seed(tc.seed + 1 + rank)
    sampler, loader = _batches(data, tc, rank, world)
    total_steps = max(1, tc.epochs * len(loader))
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: max(0.0, 1.0 - step / total_steps) ** tc.poly_power
    )
    return _Run(
        config, supervised, data, terms, model, optimizer, gen, sampler, loader, total_steps,
        scheduler, out_dir / CHECKPOINT_NAME, rank, world, device,
    )


def _resume(run: _Run) -> None:
    """Continue from the run folder's checkpoint, which must be of the same kind of run."""
    ckpt_path = run.ckpt_path
    if not ckpt_path.is_file():
        raise FileNotFoundError(f"--resume: {ckpt_path} does not exist")
    state = load_checkpoint(ckpt_path)
    if bool(state.get("supervised", False)) != run.supervised:
        kind = "supervised" if state.get("supervised") else "self-supervised"
        raise ValueError(f"--resume: {ckpt_path} holds a {kind} run; train it the same way")
    run.model.load_state_dict(state["model"])
    run.optimizer.load_state_dict(state["optimizer"])
    run.scheduler.load_state_dict(state["scheduler"])
    run.epoch, run.step = state["epoch"], state["step"]


def _train_epoch(
    run: _Run, net: torch.nn.Module, bar: tqdm, started: float, budget_s: float
) -> tuple[dict[str, float], bool]:
    """One pass over the batches: the epoch's mean loss terms, and whether the wall-clock
    budget ran out in it (on any rank, so that all stop at the same step)."""
    sums = dict.fromkeys(run.terms, 0.0)
    count = 0
    out_of_time = False
    net.train()
    for images, masks in run.loader:
        losses = train_step(net, images, masks, run.config, run.gen, run.device, run.supervised)
        run.optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        run.optimizer.step()
        run.scheduler.step()
        run.step += 1
        count += 1
        for k in run.terms:
            sums[k] += float(losses[k])
        bar.update(1)
        bar.set_postfix({k: f"{float(losses[k]):.3f}" for k in run.terms}, epoch=run.epoch)
        if _any_rank(time.monotonic() - started > budget_s, run.device):
            out_of_time = True
            break
    return {k: sums[k] / max(1, count) for k in run.terms}, out_of_time


def _train_epochs(run: _Run, net: torch.nn.Module, started: float) -> tuple[str, dict]:
    """The epochs left, a checkpoint after each; why they stopped ("epochs" or "budget")
    and the mean loss terms of the last one (NaN when none ran)."""
    tc = run.config.train
    budget_s = math.inf if tc.max_minutes is None else tc.max_minutes * 60.0
    stopped_by = "epochs"
    means = dict.fromkeys(run.terms, float("nan"))
    bar = tqdm(
        total=run.total_steps, initial=run.step, disable=run.rank != 0, desc="train", unit="step"
    )
    while run.epoch < tc.epochs and stopped_by == "epochs":
        if isinstance(run.sampler, DistributedSampler):
            run.sampler.set_epoch(run.epoch)
        means, out_of_time = _train_epoch(run, net, bar, started, budget_s)
        if out_of_time:
            stopped_by = "budget"
        if stopped_by == "epochs":
            run.epoch += 1
        run.checkpoint()
    bar.close()
    return stopped_by, means


def train_offline(
    labels_dir: str | Path,
    config: Config,
    out_dir: str | Path,
    resume: bool = False,
    init: str | Path | None = None,
    supervised: bool = False,
) -> dict:
    """Train on the label set in ``labels_dir``; checkpoints go to ``out_dir``. ``init``
    fine-tunes from a checkpoint's weights with a fresh optimiser and schedule.
    ``supervised`` trains the same network on the set's ground-truth masks instead of its
    PU labels: the upper bound that self-supervision is measured against.

    Returns a summary: epochs and steps done, minutes, why it stopped, the mean loss terms
    of the last epoch, the init, whether supervised, and the checkpoint path.
    """
    if resume and init is not None:
        raise ValueError("--resume continues the run's own checkpoint; leave out --init")
    weights = None
    if init is not None:
        weights, config = init_weights(config, init)
    started = time.monotonic()
    if config.train.threads:
        torch.set_num_threads(config.train.threads)
    run = _prepare(labels_dir, config, out_dir, weights, supervised)
    if resume:
        _resume(run)
    model = run.model
    # the supervised loss leaves the prototypes and the view head without gradients
    net: torch.nn.Module = model
    if run.world > 1:
        net = DistributedDataParallel(model, find_unused_parameters=supervised)
    stopped_by, means = _train_epochs(run, net, started)
    if run.rank == 0 and model.bank is not None and not supervised:
        remember_label_set(model, run.data, run.config.train.seed, run.device)
        run.checkpoint()
    if dist.is_initialized():
        dist.barrier()
    return {
        "labels": str(labels_dir),
        "init": None if init is None else str(init),
        "supervised": supervised,
        "frames": len(run.data),
        "processes": run.world,
        "epochs_done": run.epoch,
        "steps": run.step,
        "minutes": (time.monotonic() - started) / 60.0,
        "stopped_by": stopped_by,
        "last_epoch_losses": means,
        "checkpoint": str(run.ckpt_path),
    }


def main() -> None:
    """Entry point for torchrun (the `online-trav train` command calls train_offline)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--labels", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--init", default=None, help="fine-tune from this checkpoint's weights")
    parser.add_argument("--supervised", action="store_true", help="train on the gt masks")
    args = parser.parse_args()
    config = load_config(args.config, args.overrides)
    summary = train_offline(
        args.labels, config, args.out, args.resume, args.init, args.supervised
    )
    if not dist.is_initialized() or dist.get_rank() == 0:
        (Path(args.out) / "train_summary.json").write_text(json.dumps(summary, indent=2))
        print(json.dumps(summary, indent=2))
    if dist.is_initialized():
        dist.destroy_process_group()


if __name__ == "__main__":
    main()
