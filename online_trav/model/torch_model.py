"""The traversability network: PSPNet encoder f, flow g and heads, as one nn.Module."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from online_trav.config import ModelConfig
from online_trav.model.backbone import ResNet, load_weights
from online_trav.model.methods import method_of
from online_trav.model.preprocess import (
    image_size,
    normalise,
    resize_images,
    to_float_batch,
    working_size,
)
from online_trav.model.pspnet import PyramidPooling
from online_trav.model.readout import BankReadout

HEAD_MODULES = ("flow", "centre", "prototypes", "bank", "local")
"""What the online fast path trains: the heads on cached features, and the local appearance
branch, which is small enough to train on images at a head step's cadence."""


@contextmanager
def evaluating(model: nn.Module) -> Iterator[nn.Module]:
    """The model in eval mode (BatchNorm on its running statistics) for the block, then back
    in the mode it was in, also when the block raises."""
    was_training = model.training
    model.eval()
    try:
        yield model
    finally:
        model.train(was_training)


def pad_borders(model: nn.Module, mode: str) -> None:
    """Every padded convolution of ``model`` pads by ``mode``. Zeros tell a CNN where the
    image border is, so deep cells know their place in the picture; a copy of the border
    ('replicate') or its mirror ('reflect') says nothing of it. The weights and their names
    stay as they are."""
    for module in model.modules():
        if isinstance(module, nn.Conv2d) and any(module.padding):
            module.padding_mode = mode


def _resized(maps: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """B x h x w maps bilinearly resized to ``size``."""
    return F.interpolate(maps[:, None], size=size, mode="bilinear", align_corners=False)[:, 0]


def blend(cells: torch.Tensor, local: torch.Tensor, share: float) -> torch.Tensor:
    """The published score: the weighted geometric mean cells^(1 - share) * local^share of
    the cells' readout and the local appearance score (both in [0, 1])."""
    if share >= 1.0:
        return local
    tiny = 1e-6
    return cells.clamp(min=tiny) ** (1.0 - share) * local.clamp(min=tiny) ** share


class TravModel(nn.Module):
    """``forward`` takes normalised images and returns everything the losses need;
    ``score`` takes raw RGB images and returns traversability in [0, 1] at their size.

    The parameters split in two: the heads (flow g, centre C_p, prototypes), which online
    learning updates fast on cached encoder features, and the encoder (backbone, pyramid
    pooling, view head), which it updates at a slower cadence on images."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.bank: BankReadout | None = None
        self.backbone = ResNet(cfg.backbone, cfg.output_stride, cfg.width)
        if cfg.weights:
            load_weights(self.backbone, cfg.weights)
        d = cfg.feature_dim
        self.encoder = PyramidPooling(
            self.backbone.out_channels, cfg.pyramid_bins, cfg.pyramid_channels, d
        )
        self.view_head: nn.Module | None = None
        self.local: nn.Module | None = None
        self.method = method_of(cfg.method)
        self.method.build(self, cfg, d)
        pad_borders(self, cfg.padding)
        if self.local is not None:  # its borders must not tell where in the picture it is
            pad_borders(self.local, "replicate")

    def remember(self, z: torch.Tensor, cells: torch.Tensor) -> None:
        """Show the readout bank (where the readout has one) flow vectors ``z`` of frames as
        they are, with their cell labels: the one way the bank is filled, offline from a label
        set and online from each head step's batch."""
        if self.bank is not None:
            self.bank.remember(z, cells)

    def is_head(self, name: str) -> bool:
        """Whether a parameter or buffer name (as in ``named_parameters``) is a head's."""
        return name.split(".", 1)[0] in HEAD_MODULES

    def head_parameters(self) -> list[nn.Parameter]:
        return [p for n, p in self.named_parameters() if self.is_head(n)]

    def encoder_parameters(self) -> list[nn.Parameter]:
        return [p for n, p in self.named_parameters() if not self.is_head(n)]

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Encoder features f (B x d x h x w) of normalised images."""
        return self.encoder(self.backbone(x))

    def heads(
        self,
        features: torch.Tensor,
        cluster_into_flow: bool = True,
        flow: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]] | None = None,
    ) -> dict[str, torch.Tensor]:
        """What the losses need from encoder features: flow z, logdet, p, prototype
        similarities; the fast path of online learning calls it on cached features.
        ``cluster_into_flow=False`` keeps the clustering loss's gradient out of the flow
        (it then trains the prototypes alone). ``flow``: a traced copy of ``self.flow``
        sharing its weights, to run in its place."""
        z, logdet = (flow or self.flow)(features)
        clustered = z if self.cfg.cluster_on == "flow" else features
        return {
            "features": features,
            "flow": z,
            "logdet": logdet,
            "p": self.centre(z),
            # clustering the encoder's features keeps f from collapsing; the flow's log-det
            # keeps g from collapsing f; together p cannot become constant
            "prototype_logits": self.prototypes(
                clustered if cluster_into_flow else clustered.detach()
            ),
        }

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """x: normalised B x 3 x H x W. Returns features f, flow z, logdet and p (B x h x w),
        prototype similarities (B x K x h x w) and the view head's output (the autoencoder:
        features and the reconstruction)."""
        return self.method.forward(self, self.encode(x), x)

    def readout(self, z: torch.Tensor) -> torch.Tensor:
        """Scores p (B x h x w) of flow vectors: the bank's once it holds enough cells, else
        the centre's (which training always shapes, and the losses always use)."""
        if self.bank is not None and self.bank.ready:
            return self.bank(z)
        return self.centre(z)

    def prepare(self, images: np.ndarray | torch.Tensor | list) -> torch.Tensor:
        """Raw RGB images -> normalised batch at the working size. uint8 arrays (the
        sensor's form) are area-averaged as the replay memory and the label sets store
        frames; tensors and float arrays are resized by torch."""
        if not isinstance(images, torch.Tensor):
            images = resize_images(images, self.cfg.image_height, self.cfg.output_stride)
        x = to_float_batch(images).to(self.backbone.conv1.weight.device)
        size = working_size(*x.shape[-2:], self.cfg.image_height, self.cfg.output_stride)
        if tuple(x.shape[-2:]) != size:
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
        return normalise(x, self.cfg.pixel_mean, self.cfg.pixel_std)

    @property
    def reads_cells(self) -> bool:
        """Whether the score reads the cells (encoder, flow, centre, prototypes): not where
        it is the local appearance branch's alone (``model.local_share`` 1)."""
        return self.local is None or self.cfg.local_share < 1

    @torch.no_grad()
    def score(
        self,
        images: np.ndarray | torch.Tensor | list,
        local: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Per-pixel traversability (B x H x W, in [0, 1]) at the images' own resolution;
        where the score is the local branch's alone, without running the encoder, and with
        ``local`` (the branch's logits from another runtime: ``OnnxBranch``) where given."""
        if self.reads_cells:
            return self.score_with_features(images)[0]
        # the branch alone (the whole model's eval() is 1.6 ms); another runtime has no
        # modes to set (the branch's eval() and back took 0.45 ms of a frame)
        branch = self.local if local is None else local
        with nullcontext() if local is not None else evaluating(self.local):
            score = torch.sigmoid(branch(self.prepare(images)))
        return _resized(score, image_size(images)).clamp(0.0, 1.0).cpu()

    @torch.no_grad()
    def score_with_features(
        self,
        images: np.ndarray | torch.Tensor | list,
        cells: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(scores as ``score`` gives them, encoder features B x d x h x w at the working
        size): the predictor keeps the features for the fast path of online learning.
        ``cells``, a traced copy of this model's encoder and flow (``TracedCells``, the
        paper's method only), runs them in its place."""
        with evaluating(self):
            x = self.prepare(images)
            if cells is not None:
                if not self.method.traceable:
                    name = self.method.name
                    raise ValueError(f"a traced graph scores the paper's method, not {name}")
                z, features = cells(x)
                p = self.readout(z)
            else:
                p, features = self._cell_scores(x)
            local = torch.sigmoid(self.local(x)) if self.local is not None else None
        size = image_size(images)
        p = _resized(p, size).clamp(0.0, 1.0)
        if local is not None:
            p = blend(p, _resized(local, size), self.cfg.local_share)
        return p.cpu(), features

    def _cell_scores(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(p per cell, encoder features) of normalised images, by the method's rule."""
        features = self.encode(x)
        return self.method.cell_scores(self, features, x), features
