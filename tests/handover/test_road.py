import dataclasses
import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from handover.road import MIN_LATERAL_SCALE_M, RoadFrame

STRAIGHT = RoadFrame(np.array([[0.0, 0.0], [500.0, 0.0]]), 14.0)
# East for 100 m, then north for 100 m: a left-hand bend at (100, 0).
BEND = RoadFrame(np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]]), 10.0)


def test_straight_projection_and_left_positive():
    s, d = STRAIGHT.to_road(np.array([[175.0, -3.0], [175.0, 3.0], [0.0, 0.0], [500.0, 7.0]]))
    np.testing.assert_allclose(s, [175.0, 175.0, 0.0, 500.0])
    np.testing.assert_allclose(d, [-3.0, 3.0, 0.0, 7.0])
    assert STRAIGHT.length_m == 500.0


def test_reversed_centreline_flips_sign_of_d_and_s():
    westward = RoadFrame([[500.0, 0.0], [0.0, 0.0]], 14.0)
    s, d = westward.to_road(np.array([[175.0, 3.0]]))
    assert s[0] == pytest.approx(325.0)
    assert d[0] == pytest.approx(-3.0)  # north is to the right when driving west


def test_single_point_input_gives_length_one_arrays():
    s, d = STRAIGHT.to_road(np.array([10.0, 2.0]))
    assert s.shape == (1,) and d.shape == (1,)
    assert (s[0], d[0]) == pytest.approx((10.0, 2.0))
    s, d = STRAIGHT.to_road(np.empty((0, 2)))
    assert s.shape == (0,) and d.shape == (0,)


def test_beyond_ends_extends_the_end_segments():
    s, d = STRAIGHT.to_road(np.array([[-10.0, 2.0], [510.0, -2.0]]))
    np.testing.assert_allclose(s, [-10.0, 510.0])
    np.testing.assert_allclose(d, [2.0, -2.0])  # perpendicular, not the distance to the end
    s, d = BEND.to_road(np.array([[-5.0, -1.0], [99.0, 130.0]]))
    np.testing.assert_allclose(s, [-5.0, 230.0])
    np.testing.assert_allclose(d, [-1.0, 1.0])


def test_bend():
    pts = np.array([[50.0, 5.0], [95.0, 50.0], [105.0, 50.0], [110.0, -10.0]])
    s, d = BEND.to_road(pts)
    np.testing.assert_allclose(s, [50.0, 150.0, 150.0, 100.0])
    # West of the northbound leg is its left; the outer corner is right of the road.
    np.testing.assert_allclose(d, [5.0, 5.0, -5.0, -math.hypot(10.0, 10.0)])


def test_matches_shapely_on_a_random_polyline():
    rng = np.random.default_rng(7)
    steps = rng.uniform(5.0, 40.0, size=(20, 1)) * np.stack(
        [np.cos(a := rng.uniform(-1.2, 1.2, 20)), np.sin(a)], axis=1
    )
    centreline = np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])
    road = RoadFrame(centreline, 12.0)
    line = LineString(centreline)
    pts = rng.uniform(centreline.min(0) - 20.0, centreline.max(0) + 20.0, size=(2000, 2))
    s, d = road.to_road(pts)
    inside = (s > 0.0) & (s < road.length_m)
    assert inside.sum() > 1000
    ref_s = np.array([line.project(Point(p)) for p in pts[inside]])
    ref_dist = np.array([line.distance(Point(p)) for p in pts[inside]])
    np.testing.assert_allclose(np.abs(d[inside]), ref_dist, atol=1e-9)
    np.testing.assert_allclose(s[inside], ref_s, atol=1e-6)
    assert road.length_m == pytest.approx(line.length)


def test_to_ground_inverts_to_road_away_from_bends():
    rng = np.random.default_rng(3)
    s = np.concatenate([rng.uniform(-20.0, 92.0, 200), rng.uniform(108.0, 130.0, 200)])
    d = rng.uniform(-7.0, 7.0, 400)
    xy = BEND.to_ground(s, d)
    assert xy.shape == (400, 2)
    s2, d2 = BEND.to_road(xy)
    np.testing.assert_allclose(s2, s, atol=1e-9)
    np.testing.assert_allclose(d2, d, atol=1e-9)
    np.testing.assert_allclose(BEND.to_ground(150.0, -5.0), [[105.0, 50.0]])


def test_tangent_heading():
    assert BEND.tangent_heading(50.0) == pytest.approx(0.0)
    assert BEND.tangent_heading(150.0) == pytest.approx(math.pi / 2)
    assert BEND.tangent_heading(100.0) == pytest.approx(math.pi / 2)  # vertex: next segment
    assert isinstance(BEND.tangent_heading(10.0), float)
    out = BEND.tangent_heading(np.array([-5.0, 99.0, 300.0]))
    np.testing.assert_allclose(out, [0.0, 0.0, math.pi / 2])
    assert RoadFrame([[0, 0], [-1, -1]], 1.0).tangent_heading(0.5) == pytest.approx(
        -3 * math.pi / 4
    )


def test_y_rel():
    assert STRAIGHT.y_rel(-3.5) == pytest.approx(-0.25)
    np.testing.assert_allclose(STRAIGHT.y_rel(np.array([7.0, 0.0])), [0.5, 0.0])


def test_immutable():
    src = np.array([[0.0, 0.0], [10.0, 0.0]])
    road = RoadFrame(src, 4.0)
    src[1, 0] = 99.0
    assert road.length_m == 10.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        road.width_m = 5.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        road.centreline[0, 0] = 1.0


@pytest.mark.parametrize(
    ("centreline", "width", "message"),
    [
        ([[0.0, 0.0]], 1.0, "N >= 2"),
        ([0.0, 1.0, 2.0], 1.0, "(N, 2)"),
        ([[0.0, 0.0], [1.0, math.nan]], 1.0, "point 1 is not finite"),
        ([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]], 1.0, "segment 1 has zero length"),
        ([["a", 0.0], [1.0, 0.0]], 1.0, "array of numbers"),
        ([[0.0, 0.0], [1.0, 0.0]], 0.0, "width_m must be a positive finite number, got 0.0"),
        ([[0.0, 0.0], [1.0, 0.0]], math.inf, "width_m"),
        ([[0.0, 0.0], [1.0, 0.0]], True, "width_m"),
    ],
)
def test_invalid(centreline, width, message):
    with pytest.raises(ValueError) as err:
        RoadFrame(centreline, width)
    assert message in str(err.value)


def test_a_narrow_road_keeps_a_lateral_gate_of_half_a_lane():
    # A one-lane road of a map: 0.15 of its 3.2 m would gate at 0.5 m; 0.15 of 10 m is 1.5 m.
    lane = RoadFrame(np.array([[0.0, 0.0], [50.0, 0.0]]), 3.2)
    assert lane.lateral_scale_m == MIN_LATERAL_SCALE_M == 10.0
    assert lane.y_rel(-1.5) == pytest.approx(-0.15)
    assert STRAIGHT.lateral_scale_m == STRAIGHT.width_m  # wide enough: its own width
