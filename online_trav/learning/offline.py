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
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, RandomSampler
from tqdm import tqdm

from online_trav.config import Config, for_labeler, load_config
from online_trav.labelset import LabelSetDataset
from online_trav.learning.checkpoint import init_weights, load_checkpoint, save_checkpoint
from online_trav.learning.step import SUPERVISED_TERMS, train_step
from online_trav.model import TravModel
from online_trav.model.loss import (
    cell_labels,
)
from online_trav.model.methods import method_of
from online_trav.model.preprocess import normalise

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
    was_training = model.training
    model.eval()
    order = torch.randperm(len(data), generator=torch.Generator().manual_seed(seed)).tolist()
    for i in tqdm(order, desc="readout bank", unit="frame"):
        image, mask = data[i]
        x = normalise(image[None].to(device), model.cfg.pixel_mean, model.cfg.pixel_std)
        z = model.flow(model.encode(x))[0]
        model.remember(z, cell_labels(mask[None].to(device), tuple(z.shape[-2:])))
    model.train(was_training)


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
    tc = config.train
    if tc.threads:
        torch.set_num_threads(tc.threads)
    rank, world, device = _setup_distributed()
    out_dir = Path(out_dir)
    ckpt_path = out_dir / CHECKPOINT_NAME
    torch.manual_seed(tc.seed)  # same initial weights on every rank
    data = LabelSetDataset(labels_dir, config.model, ground_truth=supervised)
    if not supervised:
        config = for_labeler(config, data.labels.labeler)
    if supervised and config.model.method != "ours":
        raise ValueError("--supervised trains the paper's network; leave model.method at ours")
    terms = SUPERVISED_TERMS if supervised else method_of(config.model.method).loss_terms
    model = TravModel(config.model)
    if weights is not None:
        model.load_state_dict(weights)
    model = model.to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    gen = torch.Generator().manual_seed(tc.seed + 1 + rank)
    if world > 1:
        sampler = DistributedSampler(data, num_replicas=world, rank=rank, seed=tc.seed)
    else:
        sampler = RandomSampler(data, generator=torch.Generator().manual_seed(tc.seed))
    loader = DataLoader(
        data, batch_size=tc.batch_size, sampler=sampler, num_workers=tc.workers,
        collate_fn=_as_lists,
    )
    total_steps = max(1, tc.epochs * len(loader))
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: max(0.0, 1.0 - step / total_steps) ** tc.poly_power
    )
    epoch = step = 0
    if resume:
        if not ckpt_path.is_file():
            raise FileNotFoundError(f"--resume: {ckpt_path} does not exist")
        state = load_checkpoint(ckpt_path)
        if bool(state.get("supervised", False)) != supervised:
            kind = "supervised" if state.get("supervised") else "self-supervised"
            raise ValueError(f"--resume: {ckpt_path} holds a {kind} run; train it the same way")
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        epoch, step = state["epoch"], state["step"]
    # the supervised loss leaves the prototypes and the view head without gradients
    net = DistributedDataParallel(model, find_unused_parameters=supervised) if world > 1 else model
    budget_s = math.inf if tc.max_minutes is None else tc.max_minutes * 60.0
    stopped_by = "epochs"
    means = dict.fromkeys(terms, float("nan"))

    def checkpoint() -> None:
        if rank == 0:
            save_checkpoint(
                ckpt_path, model.state_dict(), config, step=step, epoch=epoch,
                optimizer=optimizer.state_dict(), scheduler=scheduler.state_dict(),
                supervised=supervised,
            )

    bar = tqdm(total=total_steps, initial=step, disable=rank != 0, desc="train", unit="step")
    while epoch < tc.epochs and stopped_by == "epochs":
        if isinstance(sampler, DistributedSampler):
            sampler.set_epoch(epoch)
        sums = dict.fromkeys(terms, 0.0)
        count = 0
        net.train()
        for images, masks in loader:
            losses = train_step(net, images, masks, config, gen, device, supervised)
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            optimizer.step()
            scheduler.step()
            step += 1
            count += 1
            for k in terms:
                sums[k] += float(losses[k])
            bar.update(1)
            bar.set_postfix({k: f"{float(losses[k]):.3f}" for k in terms}, epoch=epoch)
            if _any_rank(time.monotonic() - started > budget_s, device):
                stopped_by = "budget"
                break
        means = {k: sums[k] / max(1, count) for k in terms}
        if stopped_by == "epochs":
            epoch += 1
        checkpoint()
    bar.close()
    if rank == 0 and model.bank is not None and not supervised:
        remember_label_set(model, data, tc.seed, device)
        checkpoint()
    if dist.is_initialized():
        dist.barrier()
    return {
        "labels": str(labels_dir),
        "init": None if init is None else str(init),
        "supervised": supervised,
        "frames": len(data),
        "processes": world,
        "epochs_done": epoch,
        "steps": step,
        "minutes": (time.monotonic() - started) / 60.0,
        "stopped_by": stopped_by,
        "last_epoch_losses": means,
        "checkpoint": str(ckpt_path),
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
