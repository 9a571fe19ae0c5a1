"""Where the detector looks: the frame's parts that hold the swarm's roads."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agent.config import load_swarm_file
from handover.camera import NadirCamera
from perception.factory import looks_at_roads, split_spec
from perception.gsd_scale import ScalePlan, within_regions
from perception.road_regions import SLABS, road_area, road_regions
from swarm_maps import SWARM_3, corridor_with_an_unbounded_road
FRAME = (1280, 720)


@pytest.fixture(scope="module")
def swarm():
    return load_swarm_file(SWARM_3)


def _inside(regions, uv: np.ndarray) -> np.ndarray:
    hit = np.zeros(len(uv), dtype=bool)
    for x0, y0, x1, y1 in regions:
        hit |= (uv[:, 0] >= x0) & (uv[:, 0] <= x1) & (uv[:, 1] >= y0) & (uv[:, 1] <= y1)
    return hit


def _road_points(view: NadirCamera, half_width_m: float) -> np.ndarray:
    """Points across and along the corridor's carriageway in ``view``'s frame pixels."""
    x = np.linspace(0.0, 500.0, 201)
    ground = np.array([(xi, yi) for xi in x for yi in (-half_width_m, 0.0, half_width_m)])
    uv = view.ground_to_pixel(ground) * FRAME[0] / view.spec.width_px
    return uv[(uv[:, 0] >= 0) & (uv[:, 0] < FRAME[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < FRAME[1])]


def test_a_straight_road_across_the_frame_is_one_band_holding_the_whole_carriageway(swarm):
    agent = swarm.agents["uav2"]
    view = NadirCamera(agent.camera, agent.pose)
    regions = road_regions(road_area(swarm.map), view, FRAME)
    assert regions is not None and len(regions) == 1
    x0, y0, x1, y1 = regions[0]
    assert (x0, x1) == (0, FRAME[0]) and (y1 - y0) < 0.6 * FRAME[1]  # about half the pixels
    assert _inside(regions, _road_points(view, 7.0)).all()


def test_the_band_still_holds_the_road_under_a_pose_error_of_the_default_size(swarm):
    """The regions come from the believed pose; the road is where the true one puts it."""
    agent = swarm.agents["uav2"]
    believed = replace(agent.pose, x=agent.pose.x + 1.5, y=agent.pose.y - 1.5,
                       yaw_rad=math.radians(3.0))
    regions = road_regions(road_area(swarm.map), NadirCamera(agent.camera, believed), FRAME)
    assert _inside(regions, _road_points(NadirCamera(agent.camera, agent.pose), 7.0)).all()


def test_a_diagonal_road_takes_at_most_a_few_runs_and_misses_none_of_it(swarm):
    agent = swarm.agents["uav2"]
    view = NadirCamera(agent.camera, replace(agent.pose, yaw_rad=math.radians(35.0)))
    regions = road_regions(road_area(swarm.map), view, FRAME)
    assert regions is not None and 2 <= len(regions) <= SLABS
    assert _inside(regions, _road_points(view, 7.0)).all()


def test_no_road_in_view_means_nothing_to_look_at_and_an_unbounded_map_the_whole_frame(swarm):
    agent = swarm.agents["uav2"]
    away = NadirCamera(agent.camera, replace(agent.pose, y=agent.pose.y + 400.0))
    assert road_regions(road_area(swarm.map), away, FRAME) == ()
    assert road_area(corridor_with_an_unbounded_road().map) is None
    assert road_regions(None, NadirCamera(agent.camera, agent.pose), FRAME) is None


def test_regions_are_tiled_at_the_plan_scale_in_frame_pixels():
    plan = ScalePlan(0.5, ((0, 0, 3840, 2160),), "given")
    tiled = within_regions(plan, ((100, 600, 3840, 1500),), 0.05, None, 1280)
    assert tiled.scale == 0.5 and "1 road regions" in tiled.reason
    xs = sorted({(x0, x1) for x0, _, x1, _ in tiled.slices})
    assert xs[0][0] == 100 and xs[-1][1] == 3840 and len(xs) == 2  # 3740 px at 0.5: 2 runs
    assert {(y0, y1) for _, y0, _, y1 in tiled.slices} == {(600, 1500)}


def test_the_spec_says_where_to_look_and_a_bad_view_is_named():
    assert not looks_at_roads("bundled") and looks_at_roads("bundled;view=roads")
    assert not looks_at_roads("yolo:m.onnx;view=frame;gsd=0.05")
    with pytest.raises(ValueError, match="view must be one of frame, roads, got 'road'"):
        split_spec("bundled;view=road")
