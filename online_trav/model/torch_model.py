"""The traversability network: PSPNet encoder f, flow g and heads, as one nn.Module."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from online_trav.config import ModelConfig
from online_trav.model.backbone import ResNet, load_weights
from online_trav.model.fastflow import FastFlow, PixelMLP
from online_trav.model.heads import CentreHead, ContrastiveHead, Prototypes, ReconstructionHead
from online_trav.model.preprocess import normalise, to_float_batch, working_size
from online_trav.model.pspnet import PyramidPooling


class TravModel(nn.Module):
    """``forward`` takes normalised images and returns everything the losses need;
    ``score`` takes raw RGB images and returns traversability in [0, 1] at their size."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.backbone = ResNet(cfg.backbone, cfg.output_stride)
        if cfg.weights:
            load_weights(self.backbone, cfg.weights)
        d = cfg.feature_dim
        self.encoder = PyramidPooling(
            self.backbone.out_channels, cfg.pyramid_bins, cfg.pyramid_channels, d
        )
        if cfg.flow == "fastflow":
            self.flow = FastFlow(
                d, cfg.flow_blocks, cfg.flow_hidden_ratio, cfg.flow_clamp, cfg.flow_seed
            )
        else:
            self.flow = PixelMLP(d, cfg.flow_hidden_ratio)
        self.centre = CentreHead(d)
        self.prototypes = Prototypes(d, cfg.prototypes)
        self.view_head: nn.Module | None = None
        if cfg.view_loss == "contrastive":
            self.view_head = ContrastiveHead(d, cfg.contrastive_hidden, cfg.contrastive_dim)
        elif cfg.view_loss == "reconstruction":
            self.view_head = ReconstructionHead(d, cfg.contrastive_hidden)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """x: normalised B x 3 x H x W. Returns features f, flow z, logdet and p (B x h x w),
        prototype similarities (B x K x h x w) and the view head's output."""
        features = self.encoder(self.backbone(x))
        z, logdet = self.flow(features)
        out = {
            "features": features,
            "flow": z,
            "logdet": logdet,
            "p": self.centre(z),
            # clustering the encoder's features keeps f from collapsing; the flow's log-det
            # keeps g from collapsing f; together p cannot become constant
            "prototype_logits": self.prototypes(z if self.cfg.cluster_on == "flow" else features),
        }
        if isinstance(self.view_head, ContrastiveHead):
            out["embedding"] = self.view_head(features)
        elif isinstance(self.view_head, ReconstructionHead):
            out["reconstruction"] = self.view_head(features, x.shape[-2:])
        return out

    def prepare(self, images: np.ndarray | torch.Tensor | list) -> torch.Tensor:
        """Raw RGB images -> normalised batch at the working size."""
        x = to_float_batch(images).to(self.centre.centre.device)
        size = working_size(*x.shape[-2:], self.cfg.image_height, self.cfg.output_stride)
        if tuple(x.shape[-2:]) != size:
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
        return normalise(x, self.cfg.pixel_mean, self.cfg.pixel_std)

    @torch.no_grad()
    def score(self, images: np.ndarray | torch.Tensor | list) -> torch.Tensor:
        """Per-pixel traversability (B x H x W, in [0, 1]) at the images' own resolution."""
        was_training = self.training
        self.eval()
        raw = to_float_batch(images)
        x = self.prepare(raw)
        features = self.encoder(self.backbone(x))
        p = self.centre(self.flow(features)[0])
        self.train(was_training)
        p = F.interpolate(p[:, None], size=raw.shape[-2:], mode="bilinear", align_corners=False)
        return p[:, 0].clamp(0.0, 1.0).cpu()
