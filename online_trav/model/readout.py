"""The bank readout: traversability as similarity to remembered positive cells.

The paper scores a cell by its flow vector's cosine to one learned centre C_p. On these
label sets that single direction learns mostly "low in the image": the score maps are
horizontal bands. The flow's vectors separate the ground truth better than that centre
reads them out: on the 5-preset report model (10 minutes, half width), scoring each held-out
cell by its 5 most similar positive training cells gave AUROC 0.887 against the centre's
0.844 (docs/design.md). So the bank keeps flow vectors of labelled
cells of frames as they are (offline: the label set's, after training; online: each head
step's cached features), first in first out, and reads them out non-parametrically;
training itself is unchanged.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

CHUNK_CELLS = 8192
"""Cells scored against the bank at once: bounds the similarity matrix's memory."""


class CellBank(nn.Module):
    """A first-in-first-out memory of L2-normalised cell vectors, kept in buffers so that
    snapshots, the weight average and checkpoints carry it like any other state."""

    def __init__(self, dim: int, size: int):
        super().__init__()
        self.register_buffer("vectors", torch.zeros(size, dim))
        self.register_buffer("pushed", torch.zeros((), dtype=torch.long))

    @property
    def filled(self) -> int:
        return min(int(self.pushed), len(self.vectors))

    @torch.no_grad()
    def push(self, cells: torch.Tensor) -> None:
        """Remember N x d cell vectors, overwriting the oldest."""
        size = len(self.vectors)
        cells = F.normalize(cells.detach(), dim=1)[-size:]
        slots = (int(self.pushed) + torch.arange(len(cells), device=cells.device)) % size
        self.vectors[slots] = cells.to(self.vectors.dtype)
        self.pushed += len(cells)

    def similarity(self, z: torch.Tensor, k: int) -> torch.Tensor:
        """Mean cosine of each cell of z (B x d x h x w) to its k most similar remembered
        vectors: B x h x w."""
        b, d, h, w = z.shape
        cells = F.normalize(z, dim=1).permute(0, 2, 3, 1).reshape(-1, d)
        bank = self.vectors[: self.filled]
        k = min(k, len(bank))
        out = [
            (chunk @ bank.t()).topk(k, dim=1, sorted=False).values.mean(dim=1)
            for chunk in cells.split(CHUNK_CELLS)
        ]
        return torch.cat(out).reshape(b, h, w)


class BankReadout(nn.Module):
    """p = (1 + s) / 2, s the mean cosine to the k nearest positive cells in the bank; with
    ``contrast`` minus that to the k nearest unlabeled cells (closer to what was driven on
    than to the rest), clamped to [0, 1]."""

    def __init__(self, dim: int, size: int, k: int, contrast: bool):
        super().__init__()
        self.k = k
        self.positives = CellBank(dim, size)
        self.unlabeled = CellBank(dim, size) if contrast else None

    @property
    def ready(self) -> bool:
        """Whether the bank holds enough to read out (else the centre's p is used)."""
        banks = [self.positives] + ([self.unlabeled] if self.unlabeled is not None else [])
        return all(bank.filled >= self.k for bank in banks)

    @torch.no_grad()
    def remember(self, z: torch.Tensor, labels: torch.Tensor) -> None:
        """Take in a training batch's flow vectors (B x d x h x w) by their cell labels
        (1 positive, 0 unlabeled)."""
        cells = z.detach().permute(0, 2, 3, 1)
        self.positives.push(cells[labels == 1])
        if self.unlabeled is not None:
            self.unlabeled.push(cells[labels == 0])

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        s = self.positives.similarity(z, self.k)
        if self.unlabeled is not None:
            s = s - self.unlabeled.similarity(z, self.k)
        return ((1.0 + s) / 2.0).clamp(0.0, 1.0)
