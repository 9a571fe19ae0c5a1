"""The detector's networks (training code, the `train` extra): each architecture gives
CenterNet's maps at stride 8, the CLI names the same architectures, and plain48 keeps the
layer names of the model trained before the architectures had names."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from perception.train.network import ARCHITECTURES, DEFAULT_ARCHITECTURE, CenterNet  # noqa: E402
from sim_fleet.render.train_detector import ARCHITECTURE_NAMES  # noqa: E402


@pytest.mark.parametrize("name", sorted(ARCHITECTURES))
def test_maps_at_stride_8(name):
    net = CenterNet(4, **ARCHITECTURES[name]).eval()
    with torch.no_grad():
        out = net(torch.zeros(1, 3, 96, 160))
    assert out.shape == (1, 1 + 4 + 4, 12, 20)  # objectness, 4 classes, box


def test_the_cli_names_every_architecture():
    assert tuple(ARCHITECTURES) == ARCHITECTURE_NAMES and DEFAULT_ARCHITECTURE in ARCHITECTURES


def test_sep32_is_cheaper_at_stride_8():
    plain, sep = (sum(p.numel() for p in CenterNet(4, **ARCHITECTURES[n]).stem.parameters())
                  for n in ("plain48", "sep32"))
    assert sep < plain / 3


def test_plain48_keeps_its_layer_names():
    keys = set(CenterNet(4, **ARCHITECTURES["plain48"]).state_dict())
    assert {"stem.3.body.0.0.weight", "stem.3.body.1.weight", "head.0.0.weight",
            "head.1.bias", "context32.1.0.weight", "lateral16.weight"} <= keys
