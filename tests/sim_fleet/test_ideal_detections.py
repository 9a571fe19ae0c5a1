"""``eval --detections ideal``: the paper's conditions, every vehicle in view exactly once."""

from __future__ import annotations

import json

import numpy as np

from sim_fleet.drones.noise import DetectionNoise
from sim_fleet.world import WorldConfig, build_world
from skyrelay.cli import main as cli


def test_ideal_detections_give_every_vehicle_in_view_once_with_its_exact_box():
    world = build_world(WorldConfig(scenario="overtaking", duration_s=15.0, seed=3,
                                    noise=DetectionNoise.ideal()))
    under_canopy = 0
    for agent, out in world.outputs.items():
        assert (out.det_vehicle >= 0).all(), f"{agent}: a false positive"
        assert (out.det.conf == 1.0).all()
        det_key = out.det_vehicle * 100_000 + out.det.frame
        gt_vehicle = np.array([out.gt_to_vehicle[int(i)] for i in out.gt.id])
        gt_key = gt_vehicle * 100_000 + out.gt.frame
        assert len(np.unique(det_key)) == len(det_key), f"{agent}: a vehicle detected twice"
        for k, visible in enumerate(out.visible_vehicles):
            seen = np.sort(out.det_vehicle[out.det.frame == k + 1])
            assert np.array_equal(seen, np.sort(visible)), f"{agent} frame {k + 1}"
        det_order, gt_order = np.argsort(det_key), np.argsort(gt_key)
        assert np.array_equal(det_key[det_order], gt_key[gt_order])
        assert np.array_equal(out.det.xywh()[det_order], out.gt.xywh()[gt_order])
        # Visibility is the box's share in the image times (1 - canopy cover): boxes wholly
        # inside the image with visibility < 1 are under a canopy, and still detected.
        xywh = out.gt.xywh()
        inside = ((xywh[:, 0] > 0) & (xywh[:, 1] > 0)
                  & (xywh[:, 0] + xywh[:, 2] < out.camera.width_px)
                  & (xywh[:, 1] + xywh[:, 3] < out.camera.height_px))
        under_canopy += int((inside & (out.gt.visibility < 0.5)).sum())
    assert under_canopy > 0, "no vehicle under a canopy: the test shows nothing about trees"


def test_ideal_noise_never_lets_a_canopy_hide_a_vehicle():
    cover = np.array([0.0, 0.5, 0.99, 1.0])
    assert np.array_equal(DetectionNoise.ideal().occlusion(cover), np.zeros(4))
    assert DetectionNoise.perfect().occlusion(cover)[-1] == 1.0  # perfect() keeps trees


def test_eval_ideal_scores_and_says_so(tmp_path):
    out = tmp_path / "ideal.json"
    assert cli(["eval", "--scenario", "free-flow", "--duration", "20", "--method", "paper",
                "--detections", "ideal", "--json", str(out)]) == 0
    document = json.loads(out.read_text())
    assert document["settings"]["detections"] == "ideal"
    paper = document["paper"]
    assert 0.0 < paper["hota"] <= 1.0 and 0.0 < paper["assa"] <= 1.0
    assert paper["mota"] > 0.95  # no misses or false positives left to cost MOTA
