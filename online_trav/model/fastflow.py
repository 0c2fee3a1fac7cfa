"""FastFlow (Yu et al. 2021): a 2D normalising flow of affine coupling blocks.

Each block splits the channels, predicts a scale and shift for the second half from the
first half with a small conv subnet (kernels alternate 3x3 and 1x1 between blocks, as in
FastFlow), soft-clamps the log-scale (FrEIA's ``clamp * 0.636 * atan(s / clamp)``) and then
permutes the channels with a fixed random permutation. The log-determinant is returned per
pixel: the sum over channels of the log-scales, so that summing it over all pixels gives
the log |det J| of the whole map.
"""

from __future__ import annotations

import math

import torch
from torch import nn

SOFT_CLAMP_GAIN = 2.0 / math.pi  # FrEIA's 0.636: keeps the clamped scale within +-clamp


class CouplingBlock(nn.Module):
    """One affine coupling block followed by a fixed channel permutation."""

    def __init__(self, channels: int, hidden: int, kernel: int, clamp: float, seed: int):
        super().__init__()
        if channels < 2:
            raise ValueError(f"a coupling block needs >= 2 channels, got {channels}")
        self.split = channels // 2
        out = channels - self.split
        self.subnet = nn.Sequential(
            nn.Conv2d(self.split, hidden, kernel, padding=kernel // 2),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, 2 * out, kernel, padding=kernel // 2),
        )
        # zero init makes every block start as the identity (Glow's choice), so training
        # begins from the encoder's own features
        nn.init.zeros_(self.subnet[-1].weight)
        nn.init.zeros_(self.subnet[-1].bias)
        self.clamp = clamp
        perm = torch.randperm(channels, generator=torch.Generator().manual_seed(seed))
        self.register_buffer("perm", perm, persistent=False)
        self.register_buffer("inv_perm", torch.argsort(perm), persistent=False)

    def _scale_shift(self, x1: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        s, t = self.subnet(x1).chunk(2, dim=1)
        return self.clamp * SOFT_CLAMP_GAIN * torch.atan(s / self.clamp), t

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x1, x2 = x[:, : self.split], x[:, self.split :]
        s, t = self._scale_shift(x1)
        y = torch.cat([x1, x2 * torch.exp(s) + t], dim=1)
        return y[:, self.perm], s.sum(dim=1)

    def inverse(self, y: torch.Tensor) -> torch.Tensor:
        y = y[:, self.inv_perm]
        y1, y2 = y[:, : self.split], y[:, self.split :]
        s, t = self._scale_shift(y1)
        return torch.cat([y1, (y2 - t) * torch.exp(-s)], dim=1)


class FastFlow(nn.Module):
    """A stack of coupling blocks; ``forward`` gives (z, per-pixel log |det J|).

    ``kernels`` cycle over the blocks: (3, 1) is FastFlow; (1,) makes every coupling look at
    one pixel only, a per-pixel Real-NVP (the paper's ablation and Wellhausen et al.'s
    density model)."""

    def __init__(
        self,
        channels: int,
        blocks: int,
        hidden_ratio: float,
        clamp: float,
        seed: int,
        kernels: tuple[int, ...] = (3, 1),
    ):
        super().__init__()
        hidden = max(1, round(channels * hidden_ratio))
        self.blocks = nn.ModuleList(
            CouplingBlock(channels, hidden, kernels[i % len(kernels)], clamp, seed + i)
            for i in range(blocks)
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logdet = x.new_zeros(x.shape[0], *x.shape[2:])
        for block in self.blocks:
            x, ld = block(x)
            logdet = logdet + ld
        return x, logdet

    def inverse(self, z: torch.Tensor) -> torch.Tensor:
        for block in reversed(self.blocks):
            z = block.inverse(z)
        return z


class PixelMLP(nn.Module):
    """Ablation "MLP instead of flow": a per-pixel two-layer MLP with no volume term."""

    def __init__(self, channels: int, hidden_ratio: float):
        super().__init__()
        hidden = max(1, round(channels * hidden_ratio))
        self.net = nn.Sequential(
            nn.Conv2d(channels, hidden, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, channels, 1)
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(x), x.new_zeros(x.shape[0], *x.shape[2:])
