"""ResNet-18/34/50 written with torch.nn under torchvision's parameter names.

torchvision is not a dependency, yet users hold torchvision ImageNet state_dicts; keeping
the names (conv1, bn1, layer1.0.conv1, layer1.0.downsample.0, ...) lets ``load_weights``
read such a file strictly. The output stride is set by replacing the strides of layer3 and
layer4 with dilation, as torchvision's ``replace_stride_with_dilation`` does (we allow it
for BasicBlock too, which torchvision refuses, because ResNet-18 is the CPU backbone).
``width`` scales every stage's channels, for CPUs that cannot afford the full trunk; only
width 1 matches torchvision's files.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

STEM_STRIDE = 4  # conv1 (stride 2) and maxpool (stride 2) of every ResNet
STAGE_CHANNELS = (64, 128, 256, 512)


def _conv3x3(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False)


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(
        self, cin: int, width: int, stride: int, dilation: int, downsample: nn.Module | None
    ) -> None:
        super().__init__()
        self.conv1 = _conv3x3(cin, width, stride, dilation)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = _conv3x3(width, width, 1, dilation)
        self.bn2 = nn.BatchNorm2d(width)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(
        self, cin: int, width: int, stride: int, dilation: int, downsample: nn.Module | None
    ) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = _conv3x3(width, width, stride, dilation)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, width * self.expansion, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(width * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


ARCHS: dict[str, tuple[type[nn.Module], tuple[int, int, int, int]]] = {
    "resnet18": (BasicBlock, (2, 2, 2, 2)),
    "resnet34": (BasicBlock, (3, 4, 6, 3)),
    "resnet50": (Bottleneck, (3, 4, 6, 3)),
}
OUTPUT_STRIDES = (8, 16, 32)


class ResNet(nn.Module):
    """ResNet trunk up to layer4 (``fc`` exists only so torchvision files match by name)."""

    def __init__(self, arch: str, output_stride: int, width: float = 1.0) -> None:
        super().__init__()
        if arch not in ARCHS:
            raise ValueError(f"backbone {arch!r} unknown; expected one of {sorted(ARCHS)}")
        if output_stride not in OUTPUT_STRIDES:
            raise ValueError(f"output_stride {output_stride} must be one of {OUTPUT_STRIDES}")
        if width <= 0:
            raise ValueError(f"width {width} must be positive")
        block, layers = ARCHS[arch]
        channels = [max(8, round(c * width)) for c in STAGE_CHANNELS]
        self.conv1 = nn.Conv2d(3, channels[0], 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(channels[0])
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        # layer3 and layer4 trade stride for dilation until the output stride is reached
        dilate = {8: (False, True, True), 16: (False, False, True), 32: (False, False, False)}
        self._cin, self._dilation = channels[0], 1
        self.layer1 = self._make_layer(block, channels[0], layers[0], 1, False)
        stages = []
        plan = zip(channels[1:], layers[1:], dilate[output_stride], strict=True)
        for width, n, use_dilation in plan:
            stages.append(self._make_layer(block, width, n, 2, use_dilation))
        self.layer2, self.layer3, self.layer4 = stages
        self.fc = nn.Linear(channels[-1] * block.expansion, 1000)
        self.out_channels = channels[-1] * block.expansion
        self.output_stride = output_stride

    def _make_layer(
        self, block: type[nn.Module], width: int, blocks: int, stride: int, dilate: bool
    ) -> nn.Sequential:
        previous_dilation = self._dilation
        if dilate:
            self._dilation *= stride
            stride = 1
        downsample = None
        if stride != 1 or self._cin != width * block.expansion:
            downsample = nn.Sequential(
                nn.Conv2d(self._cin, width * block.expansion, 1, stride=stride, bias=False),
                nn.BatchNorm2d(width * block.expansion),
            )
        mods = [block(self._cin, width, stride, previous_dilation, downsample)]
        self._cin = width * block.expansion
        mods += [block(self._cin, width, 1, self._dilation, None) for _ in range(1, blocks)]
        return nn.Sequential(*mods)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


def load_weights(backbone: ResNet, path: str | Path) -> None:
    """Load a local torchvision ResNet state_dict strictly (``fc.*`` is ignored)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"backbone weights {path} do not exist")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict):
        raise ValueError(f"backbone weights {path}: expected a state_dict, got {type(state)}")
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    own_shapes = {k: v.shape for k, v in backbone.state_dict().items() if not k.startswith("fc.")}
    own = set(own_shapes)
    missing, unexpected = own - set(state), set(state) - own
    if missing or unexpected:
        raise ValueError(
            f"backbone weights {path} do not fit this ResNet: missing {sorted(missing)[:5]},"
            f" unexpected {sorted(unexpected)[:5]}"
        )
    wrong = [k for k, shape in own_shapes.items() if state[k].shape != shape]
    if wrong:
        raise ValueError(
            f"backbone weights {path} do not fit this ResNet: shapes differ at {wrong[:3]}"
            " (a torchvision file needs model.width 1 and the same backbone)"
        )
    backbone.load_state_dict(state, strict=False)
