"""PSPNet encoder head: pyramid pooling over the backbone map, projected to d channels."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def _conv_bn_relu(cin: int, cout: int, kernel: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class PyramidPooling(nn.Module):
    """Zhao et al.'s pyramid pooling module: each bin size pools the map to bins x bins,
    reduces it with a 1x1 conv, and is upsampled back; all are concatenated with the input
    and fused by a 3x3 conv, then a 1x1 conv gives the per-pixel feature of ``out_dim``."""

    def __init__(self, in_channels: int, bins: list[int], branch_channels: int, out_dim: int):
        super().__init__()
        self.bins = list(bins)
        self.branches = nn.ModuleList(
            nn.Sequential(nn.AdaptiveAvgPool2d(b), _conv_bn_relu(in_channels, branch_channels, 1))
            for b in self.bins
        )
        fused = in_channels + branch_channels * len(self.bins)
        self.fuse = _conv_bn_relu(fused, out_dim, 3)
        self.project = nn.Conv2d(out_dim, out_dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        pooled = [
            F.interpolate(branch(x), size=size, mode="bilinear", align_corners=False)
            for branch in self.branches
        ]
        return self.project(self.fuse(torch.cat([x, *pooled], dim=1)))
