"""skyrelay's detector network: a small CenterNet (Zhou et al., 2019) at stride 8, in torch.

Backbone: plain 3x3 convolutions with batch norm and ReLU down to stride 8, two residual
blocks there, and wider branches at stride 16 and 32 for context, added back top-down before
the head: a bus or truck spans up to ~20 cells, and its centre cell must see both ends. The
head gives, per stride-8 cell, a vehicle-centre heatmap (objectness, a logit), ``nc`` class
logits (a softmax: which vehicle it is), the box size as ``log(size / stride)`` and the
sub-cell offset of the box centre. Objectness and class are apart so that frames whose labels
say only "vehicle" (real sets) train where vehicles are without teaching what they are.
About 430 k parameters; most sit at strides 16 and 32, where a parameter costs a quarter or
less of the compute it costs at stride 8 (training runs on a CPU).

``ExportWrapper`` puts the decoding inside the graph, so the ONNX output is in the layout of an
ultralytics YOLO export, ``1 x (4 + nc) x N`` with ``N = (H / 8) * (W / 8)``: columns ``cx, cy,
w, h`` in input pixels and the class scores: the objectness for the likeliest class, the others
scaled by their softmax share of it, zeroed except at the peaks of the objectness (a 3x3
max-pool, CenterNet's NMS). Any YOLO decoder then reads it; the few surviving neighbours of a
peak are left to its NMS.
"""

from __future__ import annotations

import torch
from torch import nn

STRIDE_PX = 8
HEATMAP_PRIOR = 0.01  # initial probability of a vehicle centre in a cell (CenterNet's bias)
PEAK_WINDOW = 3  # cells, of the max-pool that picks peaks
# CenterNet's keyword arguments by architecture name. "plain48" is the bundled model's
# network (plain 3x3 convolutions, 48 channels at stride 8); "sep32" has 32 channels at
# stride 8 in depthwise-separable residual blocks and head and 24 at stride 4, where the
# profile of plain48 (ONNX Runtime, 1280x736, 2 threads) put two thirds of the time: about
# 0.6x its time a frame, but one run of it trained worse (docs/perception.md, "What was
# tried and dropped"), so plain48 stays the default.
ARCHITECTURES = {"plain48": {}, "sep32": {"width": 32, "separable": True, "stem": (16, 24)}}
DEFAULT_ARCHITECTURE = "plain48"


def _conv(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


def _separable(c_in: int, c_out: int, relu: bool = True) -> nn.Sequential:
    """A depthwise 3x3 and a pointwise 1x1 convolution (MobileNet's), each with batch norm."""
    layers = [nn.Conv2d(c_in, c_in, 3, 1, 1, groups=c_in, bias=False), nn.BatchNorm2d(c_in),
              nn.Conv2d(c_in, c_out, 1, bias=False), nn.BatchNorm2d(c_out)]
    return nn.Sequential(*layers, *([nn.ReLU(inplace=True)] if relu else []))


class _Residual(nn.Module):
    def __init__(self, channels: int, separable: bool = False) -> None:
        super().__init__()
        if separable:
            self.body = nn.Sequential(_separable(channels, channels),
                                      _separable(channels, channels, relu=False))
        else:
            self.body = nn.Sequential(_conv(channels, channels),
                                      nn.Conv2d(channels, channels, 3, 1, 1, bias=False),
                                      nn.BatchNorm2d(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(x + self.body(x))


class CenterNet(nn.Module):
    """``forward(images (B, 3, H, W) in [0, 1])`` -> ``(B, 1 + nc + 4, H/8, W/8)``:
    objectness logit, class logits, log size (w, h) in stride units, centre offset (x, y) in
    cells."""

    def __init__(self, num_classes: int, width: int = 48, context_width: int = 96,
                 stem: tuple[int, int] = (16, 32), separable: bool = False) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.stem = nn.Sequential(_conv(3, stem[0], 2), _conv(stem[0], stem[1], 2),
                                  _conv(stem[1], width, 2), _Residual(width, separable),
                                  _Residual(width, separable))
        self.context16 = nn.Sequential(_conv(width, context_width, 2),
                                       _conv(context_width, context_width))
        self.context32 = nn.Sequential(_conv(context_width, context_width, 2),
                                       _conv(context_width, context_width))
        self.lateral16 = nn.Conv2d(context_width, width, 1)
        self.head = nn.Sequential(_separable(width, width) if separable else _conv(width, width),
                                  nn.Conv2d(width, 1 + num_classes + 4, 1))
        with torch.no_grad():
            bias = self.head[-1].bias
            bias.zero_()
            bias[0] = -torch.log(torch.tensor((1 - HEATMAP_PRIOR) / HEATMAP_PRIOR))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x8 = self.stem(images)
        x16 = self.context16(x8)
        x16 = x16 + _up(self.context32(x16), x16)
        return self.head(x8 + _up(self.lateral16(x16), x8))


def _up(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return nn.functional.interpolate(x, size=like.shape[-2:], mode="nearest")


class ExportWrapper(nn.Module):
    """The network with peak picking and box decoding, for ONNX export. ``score_power``
    raises the scores to a power (monotonic: the same peaks in the same order), calibrated so
    the detector's default confidence threshold is the model's best one
    (``perception.train.calibrate``)."""

    def __init__(self, net: CenterNet, score_power: float = 1.0) -> None:
        super().__init__()
        self.net = net
        self.score_power = score_power

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        out = self.net(images)
        nc = self.net.num_classes
        best = torch.sigmoid(out[:, :1])
        if self.score_power != 1.0:
            best = best ** self.score_power
        share = torch.softmax(out[:, 1:1 + nc], dim=1)
        heat = best * share / share.amax(dim=1, keepdim=True)
        pooled = nn.functional.max_pool2d(best, PEAK_WINDOW, 1, PEAK_WINDOW // 2)
        scores = heat * (best >= pooled).to(heat.dtype)
        b, _, h, w = out.shape
        ys = torch.arange(h, dtype=out.dtype, device=out.device).view(1, 1, h, 1).expand(b, 1, h, w)
        xs = torch.arange(w, dtype=out.dtype, device=out.device).view(1, 1, 1, w).expand(b, 1, h, w)
        reg = out[:, 1 + nc:]
        cx = (xs + reg[:, 2:3]) * STRIDE_PX
        cy = (ys + reg[:, 3:4]) * STRIDE_PX
        size = torch.exp(reg[:, :2]) * STRIDE_PX
        boxes = torch.cat([cx, cy, size, scores], dim=1)
        return boxes.flatten(2)
