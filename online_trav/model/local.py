"""The local appearance branch: what a pixel and its few neighbours look like, and nothing
of where in the picture they lie.

The wheels label the ground the vehicle drove on, which lies in the lower centre of every
frame, and the encoder sees the whole scene (its receptive field and the pyramid's global
bins cover the image): trained on those labels it learns where traversable ground usually
lies more than what it looks like (held-out position-free AUROC 0.74 on unpaved, where
position alone gets 0.5 and the supervised bound 0.95). A few dilated convolutions on the
image itself, with replicated borders, reach about 15 pixels of the working image: too
little to tell the trail's place in the scene, enough for colour and texture. Trained as a
classifier of labeled against unlabeled pixels, at one place in the picture it ranks
pixels by how much they look like ground that was driven on (docs/design.md).
"""

from __future__ import annotations

import torch
from torch import nn

CONTEXT_INPUTS = 6
"""With context: the image's mean and spread of each colour channel, as inputs of every pixel."""


def with_context(x: torch.Tensor) -> torch.Tensor:
    """B x 3 x H x W images with the scene's colours (the same at every pixel: nothing of
    place) as ``CONTEXT_INPUTS`` more channels."""
    stats = torch.cat([x.mean(dim=(2, 3)), x.std(dim=(2, 3))], dim=1)
    return torch.cat([x, stats[:, :, None, None].expand(-1, -1, *x.shape[-2:])], dim=1)


class LocalAppearance(nn.Module):
    """3x3 convolutions at ``dilations`` (each BatchNorm and ReLU), then two 1x1 layers to one
    logit a pixel, at the resolution of its input.

    BatchNorm keeps a pixel's colour as it is against the data's statistics; GroupNorm,
    which measures it against its own image's, lost a third of the gain (held-out
    position-free 0.76 against 0.88, no normalisation 0.79). Online encoder steps that
    freeze the encoder's BatchNorm leave this branch's learning (``online.trainer``)."""

    def __init__(self, channels: int, dilations: list[int], context: bool = False):
        super().__init__()
        self.context = context
        layers: list[nn.Module] = []
        width = 3 + (CONTEXT_INPUTS if context else 0)
        for dilation in dilations:
            layers += [
                nn.Conv2d(width, channels, 3, padding=dilation, dilation=dilation,
                          padding_mode="replicate"),
                nn.BatchNorm2d(channels),
                nn.ReLU(inplace=True),
            ]
            width = channels
        layers += [nn.Conv2d(width, channels, 1), nn.ReLU(inplace=True), nn.Conv2d(channels, 1, 1)]
        self.layers = nn.Sequential(*layers)
        # channels-last: oneDNN's convolutions on CPU take it without reordering (a training
        # step's forward and backward about a fifth cheaper)
        self.to(memory_format=torch.channels_last)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised B x 3 x H x W images -> B x H x W logits."""
        if self.context:
            x = with_context(x)
        return self.layers(x.contiguous(memory_format=torch.channels_last))[:, 0]
