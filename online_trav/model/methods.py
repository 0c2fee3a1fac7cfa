"""The methods a ``TravModel`` can be (``model.method``), one class each: what it builds on
the shared encoder, what its forward pass returns, how it scores a cell and what it learns
from; and the questions the rest of the code asks of a method (can it learn online, can the
predictor trace it). The paper's method is ``ours``; the two baselines are trained offline
and streamed frozen."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from online_trav.config import ModelConfig
from online_trav.model.fastflow import FastFlow, PixelMLP
from online_trav.model.heads import (
    CentreHead,
    ContrastiveHead,
    Decoder,
    Prototypes,
    ReconstructionHead,
)
from online_trav.model.local import LocalAppearance
from online_trav.model.loss import autoencoder_loss, per_dim_nll, realnvp_loss, total_loss
from online_trav.model.readout import BankReadout

Losses = dict[str, torch.Tensor]
# ``model`` below is the TravModel a method was built on (not imported: it imports this)


def _flow(cfg: ModelConfig, d: int, kernels: tuple[int, ...]) -> nn.Module:
    """The flow g: FastFlow with ``kernels`` cycling over its blocks (1x1 alone for a
    Real-NVP flow), or the per-pixel MLP of the ablation."""
    if cfg.flow == "mlp":
        return PixelMLP(d, cfg.flow_hidden_ratio)
    if cfg.flow == "realnvp":
        kernels = (1,)
    return FastFlow(
        d, cfg.flow_blocks, cfg.flow_hidden_ratio, cfg.flow_clamp, cfg.flow_seed, kernels
    )


class Ours:
    """The paper's: a flow g of encoder features, the centre C_p, prototypes and a view head,
    trained on PU labels (L_OCC, L_CE, the within-row ranking and the view loss); beside
    them the local appearance branch, which scores by default (``model.local_weight``)."""

    name = "ours"
    loss_terms = ("occ", "ce", "rank", "view", "local")
    learns_online = True  # its heads adapt on cached features
    traceable = True  # the predictor's traced encoder and flow

    def build(self, model: nn.Module, cfg: ModelConfig, d: int) -> None:
        model.flow = _flow(cfg, d, (3, 1))
        model.centre = CentreHead(d, cfg.centres)
        if cfg.readout != "centre":
            model.bank = BankReadout(d, cfg.bank_size, cfg.bank_k, cfg.readout == "contrast")
        model.prototypes = Prototypes(d, cfg.prototypes)
        if cfg.local_weight > 0:
            model.local = LocalAppearance(
                cfg.local_channels, cfg.local_dilations, cfg.local_context
            )
        if cfg.view_loss == "contrastive":
            model.view_head = ContrastiveHead(d, cfg.contrastive_hidden, cfg.contrastive_dim)
        elif cfg.view_loss == "reconstruction":
            model.view_head = ReconstructionHead(d, cfg.contrastive_hidden)

    def forward(self, model: nn.Module, features: torch.Tensor, x: torch.Tensor) -> dict:
        out = model.heads(features)
        if model.local is not None:
            out["local"] = model.local(x)
        if isinstance(model.view_head, ContrastiveHead):
            out["embedding"] = model.view_head(features)
        elif isinstance(model.view_head, ReconstructionHead):
            out["reconstruction"] = model.view_head(features, x.shape[-2:])
        return out

    def cell_scores(self, model: nn.Module, features: torch.Tensor, x: torch.Tensor):
        return model.readout(model.flow(features)[0])

    def loss(
        self, model: nn.Module, out: dict, x: torch.Tensor, m: torch.Tensor, cfg: ModelConfig
    ) -> Losses:
        return total_loss(out, m, x, cfg)


class Autoencoder:
    """The baseline after Schmid et al.: the same encoder and a decoder, no heads; a pixel
    scores by how well positives taught it to reconstruct that pixel."""

    name = "autoencoder"
    loss_terms = ("recon",)
    learns_online = False
    traceable = False

    def build(self, model: nn.Module, cfg: ModelConfig, d: int) -> None:
        model.decoder = Decoder(d, int(np.log2(cfg.output_stride)))
        # reconstruction error of positive pixels (a running mean kept by the loss): the
        # error that scores exp(-1)
        model.register_buffer("error_scale", torch.ones(()))

    def forward(self, model: nn.Module, features: torch.Tensor, x: torch.Tensor) -> dict:
        return {"features": features, "reconstruction": model.decoder(features, x.shape[-2:])}

    def cell_scores(self, model: nn.Module, features: torch.Tensor, x: torch.Tensor):
        error = (model.decoder(features, x.shape[-2:]) - x).pow(2).mean(dim=1)
        return torch.exp(-error / model.error_scale)

    def loss(
        self, model: nn.Module, out: dict, x: torch.Tensor, m: torch.Tensor, cfg: ModelConfig
    ) -> Losses:
        return autoencoder_loss(out["reconstruction"], x, m, model.error_scale)


class RealNVP:
    """The baseline after Wellhausen et al.: a density of positive cells (a flow of 1x1
    couplings) on an encoder that a contrastive loss alone shapes."""

    name = "realnvp"
    loss_terms = ("nll", "view")
    learns_online = False
    traceable = False

    def build(self, model: nn.Module, cfg: ModelConfig, d: int) -> None:
        model.flow = _flow(cfg, d, (1,))
        model.view_head = ContrastiveHead(d, cfg.contrastive_hidden, cfg.contrastive_dim)
        # centre and spread of positive cells' negative log-likelihood per dimension (running
        # means kept by the loss): the score is a sigmoid of the standardised likelihood
        model.register_buffer("nll_centre", torch.zeros(()))
        model.register_buffer("nll_scale", torch.ones(()))

    def forward(self, model: nn.Module, features: torch.Tensor, x: torch.Tensor) -> dict:
        z, logdet = model.flow(features.detach())  # the density never shapes the encoder
        return {"features": features, "flow": z, "logdet": logdet,
                "embedding": model.view_head(features)}

    def cell_scores(self, model: nn.Module, features: torch.Tensor, x: torch.Tensor):
        nll = per_dim_nll(*model.flow(features))
        return torch.sigmoid(-(nll - model.nll_centre) / model.nll_scale)

    def loss(
        self, model: nn.Module, out: dict, x: torch.Tensor, m: torch.Tensor, cfg: ModelConfig
    ) -> Losses:
        return realnvp_loss(out, m, cfg, model.nll_centre, model.nll_scale)


METHODS = {method.name: method for method in (Ours(), Autoencoder(), RealNVP())}
Method = Ours | Autoencoder | RealNVP


def method_of(name: str) -> Method:
    """The method ``model.method`` names."""
    return METHODS[name]
