"""One training step on a batch of images, shared by the offline trainer and the online
trainer's encoder steps: two augmented views per image, one forward pass, the losses of the
configured method (or the supervised bound's)."""

from __future__ import annotations

import torch

from online_trav.config import Config
from online_trav.model.augment import augment_views
from online_trav.model.loss import supervised_loss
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
    x1, m1 = augment_views(images, masks, config.augment, gen)
    x2, m2 = augment_views(images, masks, config.augment, gen)
    x = normalise(torch.cat([x1, x2]).to(device), config.model.pixel_mean, config.model.pixel_std)
    m = torch.cat([m1, m2]).to(device)
    if supervised:
        return supervised_loss(model(x)["p"], m)
    bare = model.module if hasattr(model, "module") else model  # under DDP
    return bare.method.loss(bare, model(x), x, m, config.model)
