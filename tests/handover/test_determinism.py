"""The watermark makes the decentralised run deterministic under bounded network delay."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.memory_bus import InMemoryNetwork
from sim_fleet.traffic.scripted import ScriptedVehicle, cruise

from corridor import EAST_LANES, WEST_LANES, run_script


def busy_corridor() -> list[ScriptedVehicle]:
    """Overtaking pairs, a same-lane platoon, opposing traffic and a short stop in an overlap."""
    vehicles = [
        cruise(1, 0.0, -20.0, 520.0, EAST_LANES[0], 13.0),
        cruise(2, 0.0, -40.0, 520.0, EAST_LANES[1], 15.5),
        *(cruise(10 + i, 1.0, -20.0 - 8.0 * i, 520.0, EAST_LANES[0], 11.0) for i in range(5)),
        *(cruise(20 + i, 0.5, 520.0 + 9.0 * i, -20.0, WEST_LANES[i % 2], 14.0) for i in range(4)),
    ]
    vehicles.append(ScriptedVehicle(
        30, ((0.0, 40.0, EAST_LANES[1]), (12.0, 170.0, EAST_LANES[1]), (20.0, 170.0, EAST_LANES[1]),
             (45.0, 520.0, EAST_LANES[1])),
    ))
    return vehicles


ZERO_DELAY = run_script(busy_corridor(), duration_s=50.0)


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    delay_s=st.floats(0.0, 1.0),
    jitter_s=st.floats(0.0, 1.0),
    duplicate_prob=st.floats(0.0, 0.3),
)
def test_delay_jitter_reordering_and_duplicates_below_the_bound_change_no_global_id(
    seed, delay_s, jitter_s, duplicate_prob
):
    network = InMemoryNetwork(
        delay_s=delay_s, jitter_s=jitter_s, duplicate_prob=duplicate_prob, reorder=True,
        rng=np.random.default_rng(seed),
    )
    assert run_script(busy_corridor(), duration_s=50.0, network=network) == ZERO_DELAY


def test_the_zero_delay_run_hands_every_vehicle_over():
    assert all(len(ids) == 1 for ids in ZERO_DELAY.values()), ZERO_DELAY
    assert len(ZERO_DELAY) == 12


def fast_corridor() -> list[ScriptedVehicle]:
    """Vehicles fast enough (48 m/s) to reach uav2's exit overlap before uav2 knows their ID:
    uav2's watermark to uav3 is then held back by them."""
    return [
        *(cruise(40 + i, 0.4 * i, -20.0 - 30.0 * i, 520.0, EAST_LANES[i % 2], 48.0)
          for i in range(6)),
        # First seen by uav2 in the uav1-uav2 overlap, never by uav1: uav2 finds no offer,
        # waits for its second horizon, then mints; its hold must outlast that plus the delay.
        cruise(60, 2.0, 160.0, 520.0, EAST_LANES[0], 30.0, hidden=(("uav1", 0.0, 60.0),)),
        *(cruise(50 + i, 0.3 * i, 520.0 + 30.0 * i, -20.0, WEST_LANES[i % 2], 48.0)
          for i in range(6)),
    ]


FAST_ZERO_DELAY = run_script(fast_corridor(), duration_s=40.0)


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), jitter_s=st.floats(0.0, 0.4))
def test_a_held_back_watermark_does_not_eat_into_the_network_bound(seed, jitter_s):
    # uav2 decides 4 s late (the delay from uav1) and the vehicles are in its exit overlap
    # by then: its watermark trails by seconds. Delay + jitter stay below max_wait_s (5 s)
    # minus a frame, which the hold no longer takes from.
    network = InMemoryNetwork(delay_s=4.4, jitter_s=jitter_s, reorder=True,
                              rng=np.random.default_rng(seed))
    assert run_script(fast_corridor(), duration_s=40.0, network=network) == FAST_ZERO_DELAY


def test_the_fast_zero_delay_run_hands_every_vehicle_over():
    assert all(len(ids) == 1 for ids in FAST_ZERO_DELAY.values()), FAST_ZERO_DELAY
    assert len(FAST_ZERO_DELAY) == 13
