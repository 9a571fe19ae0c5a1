"""Training targets and losses (the `train` extra): real crops, whose labels say only
"vehicle", teach objectness and boxes but never the class; a vehicle the crop cuts is
ignored, neither a vehicle nor background; trucks and buses among many cars are centred more
often; the export reads objectness as the score and the class from the softmax."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from perception.train.dataset import (  # noqa: E402
    IGNORE, AugmentParams, _centre_vehicle, centernet_targets, sample_crop)
from perception.train.loop import centernet_loss  # noqa: E402
from perception.train.network import CenterNet, ExportWrapper  # noqa: E402

NC = 4


def _targets(boxes, classes, side=64):
    heat, reg, mask = centernet_targets(np.array(boxes, float).reshape(-1, 4),
                                        np.array(classes, float), NC, (side, side))
    return (torch.from_numpy(heat[None]), torch.from_numpy(reg[None]),
            torch.from_numpy(mask[None]))


def _class_grad(agnostic: bool) -> float:
    heat, reg, mask = _targets([[16, 16, 48, 32]], [2])
    out = torch.zeros(1, 1 + NC + 4, 8, 8, requires_grad=True)
    centernet_loss(out, heat, reg, mask, torch.tensor([agnostic])).backward()
    return float(out.grad[:, 1:1 + NC].abs().sum())


def test_real_crops_teach_no_class_and_renders_do():
    assert _class_grad(agnostic=True) == 0.0
    assert _class_grad(agnostic=False) > 0.0


def test_a_cut_vehicle_is_ignored_by_the_loss():
    heat, reg, mask = _targets([[0, 0, 24, 16], [40, 40, 56, 56]], [IGNORE, 0])
    assert (heat[0, :, 0:2, 0:3] == IGNORE).all() and mask.sum() == 1  # only the whole one
    assert heat[0, 0, 6, 6] == 1.0
    out = torch.zeros(1, 1 + NC + 4, 8, 8)
    loud = out.clone()
    loud[0, 0, 0:2, 0:3] = 8.0  # a confident vehicle where the cut one lies: no cost
    assert torch.isclose(centernet_loss(out, heat, reg, mask),
                         centernet_loss(loud, heat, reg, mask))
    loud[0, 0, 4, 0] = 8.0  # ... but in the open it costs
    assert centernet_loss(loud, heat, reg, mask) > centernet_loss(out, heat, reg, mask)


def test_crops_mark_vehicles_they_cut_and_keep_whole_ones():
    image = np.full((200, 200, 3), 90, np.uint8)
    xyxy = np.array([[10.0, 90, 110, 110], [60, 60, 70, 80]])  # a bus, a car
    params = AugmentParams(crop_px=64, rotate_share=0.0, clutter_share=0.0,
                           object_centred_share=1.0, scale_range=(1.0, 1.0))
    seen = set()
    for seed in range(40):
        _, boxes, classes = sample_crop(np.random.default_rng(seed), image, xyxy,
                                        np.array([3.0, 0.0]), params)
        seen |= {int(c) for c in classes}
        assert not (boxes[classes == 3, 2:] - boxes[classes == 3, :2] < 64 * 0.7).any()
    assert {IGNORE, 0} <= seen  # the 100 px bus never fits a 64 px crop whole


def test_rare_classes_are_centred_more_often():
    rng = np.random.default_rng(0)
    classes = np.array([0.0] * 9 + [2.0])
    share = np.mean([_centre_vehicle(rng, classes) == 9 for _ in range(4000)])
    assert 0.22 < share < 0.28  # 1/sqrt(1) against 9 * 1/sqrt(9): a quarter, not a tenth


def test_export_scores_are_objectness_and_the_class_is_the_softmax_best():
    net = CenterNet(NC).eval()
    wrapper = ExportWrapper(net)
    image = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        boxes, raw = wrapper(image), net(image)
    scores = boxes[0, 4:]
    objectness = torch.sigmoid(raw[0, 0]).flatten()
    peaks = scores.amax(dim=0) > 0
    assert peaks.any()
    assert torch.allclose(scores.amax(dim=0)[peaks], objectness[peaks])
    best = raw[0, 1:1 + NC].flatten(1).argmax(dim=0)
    assert (scores.argmax(dim=0)[peaks] == best[peaks]).all()
