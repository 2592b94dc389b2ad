"""The two visual trunks the CWP consumes, with the parameter names of their checkpoints.

* :class:`DDPPODepthEncoder`: habitat-baselines' DD-PPO ``ResNetEncoder`` (ResNet-50 with
  GroupNorm, base planes 32, 16 groups, then a 3x3 compression to 128 channels), as
  Discrete-Continuous-VLN's ``VlnResnetDepthEncoder`` wraps it. A 256x256 depth image
  (normalised to [0, 1] over 0-10 m) becomes 128x4x4. Keys ``backbone.*`` / ``compression.*``
  match the ``visual_encoder`` part of ``gibson-2plus-resnet50.pth``.
* :class:`ResNet50Trunk`: torchvision's ImageNet ResNet-50 without its pooling and fc layers,
  written out here because torchvision cannot be installed beside this CPU torch. Keys
  ``conv1``/``bn1``/``layer1..4`` match torchvision's ``resnet50-*.pth``. A 224x224 image
  becomes 2048x7x7.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

RESNET50_LAYERS = (3, 4, 6, 3)


def _conv1x1(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, kernel_size=1, stride=stride, bias=False)


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, kernel_size=3, stride=stride, padding=1, bias=False)


class GNBottleneck(nn.Module):
    """habitat-baselines' ``Bottleneck``: the branch is one Sequential named ``convs``."""

    expansion = 4

    def __init__(
        self,
        inplanes: int,
        planes: int,
        ngroups: int,
        stride: int = 1,
        downsample: nn.Module | None = None,
    ) -> None:
        super().__init__()
        out = planes * self.expansion
        self.convs = nn.Sequential(
            _conv1x1(inplanes, planes),
            nn.GroupNorm(ngroups, planes),
            nn.ReLU(True),
            _conv3x3(planes, planes, stride),
            nn.GroupNorm(ngroups, planes),
            nn.ReLU(True),
            _conv1x1(planes, out),
            nn.GroupNorm(ngroups, out),
        )
        self.downsample = downsample
        self.relu = nn.ReLU(True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        return self.relu(self.convs(x) + identity)


class GNResNet(nn.Module):
    """habitat-baselines' ``ResNet`` with ``conv1`` as a Sequential(conv, GroupNorm, ReLU)."""

    def __init__(
        self,
        in_channels: int,
        base_planes: int,
        ngroups: int,
        layers: tuple[int, ...] = RESNET50_LAYERS,
    ) -> None:
        super().__init__()
        self.conv1 = nn.Sequential(
            nn.Conv2d(in_channels, base_planes, kernel_size=7, stride=2, padding=3, bias=False),
            nn.GroupNorm(ngroups, base_planes),
            nn.ReLU(True),
        )
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.inplanes = base_planes
        self.layer1 = self._make_layer(ngroups, base_planes, layers[0])
        self.layer2 = self._make_layer(ngroups, base_planes * 2, layers[1], stride=2)
        self.layer3 = self._make_layer(ngroups, base_planes * 4, layers[2], stride=2)
        self.layer4 = self._make_layer(ngroups, base_planes * 8, layers[3], stride=2)
        self.final_channels = self.inplanes
        self.final_spatial_compress = 1.0 / 2**5

    def _make_layer(self, ngroups: int, planes: int, blocks: int, stride: int = 1) -> nn.Module:
        downsample = None
        out = planes * GNBottleneck.expansion
        if stride != 1 or self.inplanes != out:
            downsample = nn.Sequential(
                _conv1x1(self.inplanes, out, stride), nn.GroupNorm(ngroups, out)
            )
        layers = [GNBottleneck(self.inplanes, planes, ngroups, stride, downsample)]
        self.inplanes = out
        layers += [GNBottleneck(out, planes, ngroups) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.conv1(x))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


class DDPPODepthEncoder(nn.Module):
    """Depth [B, 1, 256, 256] in [0, 1] -> features [B, 128, 4, 4] (see module doc)."""

    def __init__(self, input_size: int = 256, baseplanes: int = 32, ngroups: int = 16) -> None:
        super().__init__()
        self.backbone = GNResNet(1, baseplanes, ngroups)
        spatial = input_size // 2  # the encoder average-pools by 2 first
        final_spatial = int(spatial * self.backbone.final_spatial_compress)
        channels = int(round(2048 / final_spatial**2))
        self.compression = nn.Sequential(
            nn.Conv2d(self.backbone.final_channels, channels, 3, padding=1, bias=False),
            nn.GroupNorm(1, channels),
            nn.ReLU(True),
        )
        self.output_shape = (channels, final_spatial, final_spatial)

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        return self.compression(self.backbone(F.avg_pool2d(depth, 2)))


def ddppo_visual_encoder_weights(state_dict: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The ``visual_encoder`` entries of a DD-PPO policy checkpoint's ``state_dict``, renamed
    the way ``VlnResnetDepthEncoder`` does (drop ``actor_critic.net.visual_encoder.``)."""
    out = {}
    for key, value in state_dict.items():
        parts = key.split(".")
        if len(parts) > 3 and parts[2] == "visual_encoder":
            out[".".join(parts[3:])] = value
    return out


class TVBottleneck(nn.Module):
    """torchvision's ``Bottleneck`` (stride on the 3x3 conv, ResNet v1.5)."""

    expansion = 4

    def __init__(
        self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None
    ) -> None:
        super().__init__()
        self.conv1 = _conv1x1(inplanes, planes)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = _conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = _conv1x1(planes, planes * self.expansion)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        return self.relu(self.bn3(self.conv3(out)) + identity)


class ResNet50Trunk(nn.Module):
    """ImageNet-normalised RGB [B, 3, 224, 224] -> [B, 2048, 7, 7] (see module doc)."""

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.inplanes = 64
        self.layer1 = self._make_layer(64, RESNET50_LAYERS[0])
        self.layer2 = self._make_layer(128, RESNET50_LAYERS[1], stride=2)
        self.layer3 = self._make_layer(256, RESNET50_LAYERS[2], stride=2)
        self.layer4 = self._make_layer(512, RESNET50_LAYERS[3], stride=2)

    def _make_layer(self, planes: int, blocks: int, stride: int = 1) -> nn.Module:
        out = planes * TVBottleneck.expansion
        downsample = None
        if stride != 1 or self.inplanes != out:
            downsample = nn.Sequential(_conv1x1(self.inplanes, out, stride), nn.BatchNorm2d(out))
        layers = [TVBottleneck(self.inplanes, planes, stride, downsample)]
        self.inplanes = out
        layers += [TVBottleneck(out, planes) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))
