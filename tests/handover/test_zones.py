import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handover.road import RoadFrame
from handover.zones import Zone, ZoneSet

ROAD = RoadFrame(np.array([[0.0, 0.0], [500.0, 0.0]]), 14.0)
# East, then north, then west: headings relative to the tangent change along s.
WINDING = RoadFrame(np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 150.0]]), 14.0)
TWO_WAY = (Zone("eastbound", side=-1, direction=1), Zone("westbound", side=1, direction=-1))
ZONES = ZoneSet(TWO_WAY, lateral_deadband_m=1.0)


@pytest.mark.parametrize(
    ("d", "heading", "expected"),
    [
        (-3.0, 0.0, "eastbound"),
        (-3.0, 0.3, "eastbound"),
        (3.0, math.pi, "westbound"),
        (3.0, -math.pi + 0.2, "westbound"),
        (-3.0, math.pi, None),  # wrong side beyond the deadband
        (3.0, 0.0, None),
        (-3.0, math.pi / 2, None),  # across the road
        (-3.0, math.nan, None),
        (math.nan, 0.0, None),
    ],
)
def test_classify_straight(d, heading, expected):
    assert ZONES.classify(175.0, d, heading, ROAD) == expected


def test_deadband_decides_by_heading():
    assert ZONES.classify(175.0, 0.5, 0.0, ROAD) == "eastbound"
    assert ZONES.classify(175.0, -0.5, math.pi, ROAD) == "westbound"
    assert ZONES.classify(175.0, 0.0, 0.0, ROAD) == "eastbound"
    assert ZONES.classify(175.0, 1.5, 0.0, ROAD) is None  # just outside the band
    narrow = ZoneSet(TWO_WAY, lateral_deadband_m=0.0)
    assert narrow.classify(175.0, 0.5, 0.0, ROAD) is None


def test_deadband_with_both_sides_going_one_way_uses_sign_of_d():
    one_way = ZoneSet((Zone("north_half", 1, 1), Zone("south_half", -1, 1)), lateral_deadband_m=2.0)
    assert one_way.classify(10.0, 0.3, 0.0, ROAD) == "north_half"
    assert one_way.classify(10.0, -0.3, 0.0, ROAD) == "south_half"
    assert one_way.classify(10.0, 0.0, 0.0, ROAD) is None
    assert one_way.classify(10.0, 0.3, math.pi, ROAD) is None


def test_heading_is_relative_to_the_local_tangent():
    # On the northbound leg (s in [100, 200]) "towards increasing s" means heading north.
    assert ZONES.classify(150.0, -3.0, math.pi / 2, WINDING) == "eastbound"
    assert ZONES.classify(150.0, 3.0, -math.pi / 2, WINDING) == "westbound"
    assert ZONES.classify(150.0, -3.0, 0.0, WINDING) is None


def test_cos_min():
    heading = math.radians(60.0)  # cos = 0.5
    assert ZoneSet(TWO_WAY, cos_min=0.4).classify(10.0, -3.0, heading, ROAD) == "eastbound"
    assert ZoneSet(TWO_WAY, cos_min=0.6).classify(10.0, -3.0, heading, ROAD) is None


def test_classify_many_matches_classify():
    rng = np.random.default_rng(1)
    s = rng.uniform(-20.0, 280.0, 500)
    d = rng.uniform(-8.0, 8.0, 500)
    h = rng.uniform(-math.pi, math.pi, 500)
    many = ZONES.classify_many(s, d, h, WINDING)
    assert many == [ZONES.classify(*v, WINDING) for v in zip(s, d, h, strict=True)]
    assert {"eastbound", "westbound", None} == set(many)
    idx = ZONES.classify_indices(s, d, h, WINDING)
    assert [ZONES.ids[i] if i >= 0 else None for i in idx] == many
    assert ZONES.classify_many([], [], [], ROAD) == []
    with pytest.raises(ValueError, match="equal lengths"):
        ZONES.classify_many([1.0], [1.0, 2.0], [0.0], ROAD)


_STREAMS = [(1, 1), (1, -1), (-1, 1), (-1, -1)]


@settings(max_examples=300, deadline=None)
@given(
    streams=st.sets(st.sampled_from(_STREAMS), min_size=1),
    deadband=st.floats(0.0, 10.0),
    cos_min=st.floats(0.0, 0.99),
    a=st.tuples(st.floats(-50, 300), st.floats(-10, 10), st.floats(-4, 4)),
    b=st.tuples(st.floats(-50, 300), st.floats(-10, 10), st.floats(-4, 4)),
)
def test_opposing_streams_never_share_a_zone(streams, deadband, cos_min, a, b):
    zones = ZoneSet(
        tuple(Zone(f"z{i}", side, direction) for i, (side, direction) in enumerate(streams)),
        lateral_deadband_m=deadband,
        cos_min=cos_min,
    )
    za = zones.classify(*a, WINDING)
    # The same vehicle turned around is never in its old zone.
    assert za is None or zones.classify(a[0], a[1], a[2] + math.pi, WINDING) != za
    zb = zones.classify(*b, WINDING)
    if za is not None and za == zb:
        along_a = math.cos(a[2] - WINDING.tangent_heading(a[0]))
        along_b = math.cos(b[2] - WINDING.tangent_heading(b[0]))
        assert along_a * along_b > 0.0
        assert np.sign(along_a) == zones.direction_of(za)


def test_lookups():
    assert ZONES.direction_of("eastbound") == 1
    assert ZONES.direction_of("westbound") == -1
    assert ZONES.side_of("westbound") == 1
    assert ZONES.ids == ("eastbound", "westbound")
    assert "eastbound" in ZONES and "northbound" not in ZONES
    assert len(ZONES) == 2 and [z.id for z in ZONES] == ["eastbound", "westbound"]
    with pytest.raises(KeyError, match="northbound"):
        ZONES.direction_of("northbound")


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: Zone("a b", 1, 1), "zone id"),
        (lambda: Zone("z", 2, 1), "side=2"),
        (lambda: Zone("z", 1, 0), "direction must be -1 or +1, got direction=0"),
        (lambda: ZoneSet((Zone("a", 0, 1), Zone("b", 1, 1))), "same stream"),
        (lambda: Zone("z", True, 1), "side=True"),
        (lambda: Zone("z", 1, 2), "direction=2"),
        (lambda: ZoneSet(()), "at least one zone"),
        (lambda: ZoneSet((Zone("z", 1, 1), Zone("z", -1, 1))), "duplicate zone id 'z'"),
        (lambda: ZoneSet((Zone("a", 1, 1), Zone("b", 1, 1))), "'a' and 'b' are the same stream"),
        (lambda: ZoneSet(TWO_WAY, lateral_deadband_m=-1.0), "lateral_deadband_m"),
        (lambda: ZoneSet(TWO_WAY, cos_min=1.0), "cos_min must be in [0, 1), got 1.0"),
        (lambda: ZoneSet(TWO_WAY, cos_min=-0.1), "cos_min"),
    ],
)
def test_invalid(build, message):
    with pytest.raises(ValueError) as err:
        build()
    assert message in str(err.value)
