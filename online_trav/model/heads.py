"""Heads on top of the encoder and flow: traversability centre, prototypes, view heads."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def cosine_map(z: torch.Tensor, vectors: torch.Tensor) -> torch.Tensor:
    """Cosine similarity of each pixel of z (B, C, h, w) to each of K vectors (K, C):
    (B, K, h, w)."""
    return torch.einsum("bchw,kc->bkhw", F.normalize(z, dim=1), F.normalize(vectors, dim=1))


class CentreHead(nn.Module):
    """Learned centre C_p; traversability p = (1 + cos(z, C_p)) / 2 per pixel. With several
    centres p takes the nearest, so traversable materials that look unlike each other
    (a dirt trail, short grass) need not share one direction of z. One centre is stored as
    the paper's single vector, so checkpoints from before several existed still load."""

    def __init__(self, dim: int, count: int = 1):
        super().__init__()
        shape = (dim,) if count == 1 else (count, dim)
        self.centre = nn.Parameter(F.normalize(torch.randn(shape), dim=-1))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        cos = cosine_map(z, self.centre.view(-1, z.shape[1]))
        return (1.0 + cos.max(dim=1).values) / 2.0


class Prototypes(nn.Module):
    """K learnable prototypes; gives cosine similarities of each pixel to each (B, K, h, w)."""

    def __init__(self, dim: int, count: int):
        super().__init__()
        self.weight = nn.Parameter(F.normalize(torch.randn(count, dim), dim=1))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return cosine_map(z, self.weight)


class ContrastiveHead(nn.Module):
    """SimCLR projection: global average pool, two-layer MLP with ReLU, L2-normalised."""

    def __init__(self, dim: int, hidden: int, out_dim: int):
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(dim, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, out_dim)
        )

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        pooled = F.adaptive_avg_pool2d(features, 1).flatten(1)
        return F.normalize(self.mlp(pooled), dim=1)


class ReconstructionHead(nn.Module):
    """Ablation "reconstruction instead of contrastive": decodes the normalised image."""

    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(dim, hidden, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(hidden, 3, 1)
        )

    def forward(self, features: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        return F.interpolate(self.net(features), size=size, mode="bilinear", align_corners=False)


class Decoder(nn.Module):
    """The autoencoder baseline's decoder: from the feature grid back to the normalised
    image, doubling the resolution ``stages`` times (upsample, 3x3 conv, BatchNorm, ReLU),
    halving the width each time, then a 1x1 conv to RGB."""

    def __init__(self, dim: int, stages: int):
        super().__init__()
        layers: list[nn.Module] = []
        width = dim
        for _ in range(stages):
            out = max(width // 2, 16)
            layers += [
                nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
                nn.Conv2d(width, out, 3, padding=1, bias=False),
                nn.BatchNorm2d(out),
                nn.ReLU(inplace=True),
            ]
            width = out
        layers.append(nn.Conv2d(width, 3, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, features: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        out = self.net(features)
        if tuple(out.shape[-2:]) != tuple(size):
            out = F.interpolate(out, size=size, mode="bilinear", align_corners=False)
        return out
