"""The predictor's copy of the model, made faster at each snapshot.

In eval mode a BatchNorm is a fixed per-channel affine map, so it folds into the
convolution before it: one op instead of two, the same scores to float rounding
(1e-7). On one CPU thread, 192 x 512 frames, the default model scored in 0.84 of the time
(interleaved medians of 15, loaded machine).
"""

from __future__ import annotations

from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

_NUMBERED = ("1", "2", "3")
"""ResNet names its pairs conv1/bn1, conv2/bn2, conv3/bn3 (stem and blocks)."""


def fold_batchnorm(model: nn.Module) -> nn.Module:
    """In place, for a model in eval mode that is never trained again: every Conv2d that a
    BatchNorm2d directly follows (a named pair, or neighbours in a Sequential) absorbs it,
    and the BatchNorm becomes an Identity. Returns the model."""
    if model.training:
        raise ValueError("fold_batchnorm needs a model in eval mode (it bakes in the statistics)")
    for module in model.modules():
        for i in _NUMBERED:
            conv, bn = getattr(module, f"conv{i}", None), getattr(module, f"bn{i}", None)
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                setattr(module, f"conv{i}", fuse_conv_bn_eval(conv, bn))
                setattr(module, f"bn{i}", nn.Identity())
        if isinstance(module, nn.Sequential):
            for j in range(len(module) - 1):
                conv, bn = module[j], module[j + 1]
                if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                    module[j] = fuse_conv_bn_eval(conv, bn)
                    module[j + 1] = nn.Identity()
    return model
