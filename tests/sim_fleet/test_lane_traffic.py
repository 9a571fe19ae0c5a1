import numpy as np
import pytest

from sim_fleet.traffic.lane_traffic import LANES, free_flow, road_length_for


def test_the_road_is_as_long_as_n_footprints_overlapping():
    assert road_length_for(1, 120.0, 40.0) == 120.0
    assert road_length_for(50, 120.0, 40.0) == 50 * 120.0 - 49 * 40.0
    with pytest.raises(ValueError, match="overlap"):
        road_length_for(3, 40.0, 40.0)


def test_the_road_is_full_from_the_first_frame_and_no_two_vehicles_meet_in_a_lane():
    length = 500.0
    table = free_flow(length, 10.0, np.random.default_rng(0))
    assert table.x.min() >= 0.0 and table.x.max() <= length
    at_start = table.t == 0.0
    assert at_start.sum() > 4 * length / 100.0  # every lane holds vehicles at once
    for lane in LANES:
        rows = table.y == lane.y_m
        assert np.all(np.cos(table.heading[rows]) * lane.direction > 0.99)
        assert np.all(table.speed[rows] == lane.speed_mps)
        for t in np.unique(table.t[rows])[::10]:
            here = rows & (table.t == t)
            order = np.argsort(table.x[here])
            x, half = table.x[here][order], table.length[here][order] / 2
            assert np.all(np.diff(x) > half[1:] + half[:-1])  # bumpers never touch
    assert set(np.unique(table.lane)) == {0, 1}


def test_bad_inputs_are_named():
    rng = np.random.default_rng(0)
    for kwargs, name in (({"length_m": 0.0, "duration_s": 1.0}, "length"),
                         ({"length_m": 10.0, "duration_s": -1.0}, "duration"),
                         ({"length_m": 10.0, "duration_s": 1.0, "gap_m": (5.0, 1.0)}, "gap")):
        with pytest.raises(ValueError, match=name):
            free_flow(rng=rng, **kwargs)
