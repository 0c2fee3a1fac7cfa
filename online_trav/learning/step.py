"""One training step on a batch of images, shared by the offline trainer and the online
trainer's encoder steps: two augmented views per image, one forward pass, the losses of the
configured method (or the supervised bound's)."""

from __future__ import annotations

import torch

from online_trav.config import Config
from online_trav.model.augment import augment_views
from online_trav.model.loss import local_pu_loss, supervised_loss
from online_trav.model.preprocess import normalise

SUPERVISED_TERMS = ("bce",)


def train_step(
    model: torch.nn.Module,
    images: list[torch.Tensor],
    masks: list[torch.Tensor],
    config: Config,
    gen: torch.Generator,
    device: torch.device,
    supervised: bool = False,
) -> dict[str, torch.Tensor]:
    """Two augmented views per image, one forward pass over the 2N views; returns losses:
    the paper's on PU labels, or with ``supervised`` the cross-entropy on gt masks."""
    dense = config.model.dense_weight > 0 and not supervised
    views = [augment_views(images, masks, config.augment, gen, dense) for _ in range(2)]
    x = torch.cat([v[0] for v in views]).to(device)
    x = normalise(x, config.model.pixel_mean, config.model.pixel_std)
    m = torch.cat([v[1] for v in views]).to(device)
    if supervised:
        return supervised_loss(model(x)["p"], m)
    bare = model.module if hasattr(model, "module") else model  # under DDP
    out = model(x)
    if dense:  # where each view's pixels came from, for the dense view loss
        out["source_pixels"] = torch.cat([v[2] for v in views]).to(device)
    return bare.method.loss(bare, out, x, m, config.model)


def local_loss(
    model: torch.nn.Module,
    images: list[torch.Tensor],
    masks: list[torch.Tensor],
    config: Config,
    gen: torch.Generator,
    device: torch.device,
    frozen_norms: bool = False,
) -> torch.Tensor:
    """The local appearance branch's loss on one augmented view of each image: the online
    fast path's share of it. It reads images, not cached encoder features, and costs a
    fraction of an encoder step, so head steps train it too. Its BatchNorm statistics learn
    with it, unless ``frozen_norms`` (they then normalise and stay as they are)."""
    x, m = augment_views(images, masks, config.augment, gen)
    x = normalise(x.to(device), config.model.pixel_mean, config.model.pixel_std)
    model.local.train()
    if frozen_norms:
        freeze_norms(model.local)
    logits = model.local(x)
    return config.model.local_weight * local_pu_loss(logits, m.to(device), config.model.pu_prior)


def freeze_norms(module: torch.nn.Module, keep: set[torch.nn.Module] | None = None) -> None:
    """Every BatchNorm in ``module`` but those in ``keep`` into eval mode: it normalises with
    its running statistics and leaves them as they are."""
    for norm in module.modules():
        if isinstance(norm, torch.nn.modules.batchnorm._BatchNorm) and norm not in (keep or ()):
            norm.eval()
