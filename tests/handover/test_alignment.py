"""Online alignment of an upstream's offers with a drone's own view (handover/alignment.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from handover.alignment import EdgeAlignment, fit_offset
from handover.params import HandoverParams
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import cruise, ideal_trackers

from corridor import EAST_LANES, FRAME_S, swarm, vehicle_gids


def pairs_of(true_ds: float, a: float, b: float, rng: np.random.Generator) -> np.ndarray:
    """Rows t, s own, ds, dd, vehicle: 10 vehicles sampled 4 times each across the overlap,
    each also paired with the car 8 m ahead in its queue and with two strangers."""
    rows = []
    for vehicle in range(10):
        for k in range(4):
            s = 155.0 + 12.0 * k + rng.normal(0.0, 1.0)
            noise = rng.normal(0.0, 0.1, 2)
            rows.append((vehicle + k, s, true_ds + noise[0], a + b * (s - 175.0) + noise[1],
                         vehicle))
            if vehicle < 8:
                rows.append((vehicle + k, s, true_ds + 8.0 + noise[0] + rng.normal(0.0, 0.5),
                             a + b * (s - 175.0) + noise[1], vehicle))
            for _ in range(2):
                rows.append((vehicle + k, s, rng.uniform(-15, 15), rng.uniform(-15, 15), vehicle))
    return np.array(rows)


@pytest.mark.parametrize("true_ds, a, b", [(2.0, 3.0, 0.05), (-1.0, -8.5, -0.03), (0.0, 0.0, 0.0)])
def test_the_offset_most_vehicles_share_is_found_among_queue_gaps_and_strangers(true_ds, a, b):
    offset = fit_offset(pairs_of(true_ds, a, b, np.random.default_rng(5)))
    assert offset is not None and offset.vehicles == 10
    assert offset.ds == pytest.approx(true_ds, abs=0.15)
    for s in (155.0, 175.0, 195.0):
        assert offset.dd(s) == pytest.approx(a + b * (s - 175.0), abs=0.2)


def test_no_estimate_without_agreeing_pairs():
    rng = np.random.default_rng(1)
    strangers = np.column_stack([np.arange(6.0), rng.uniform(150, 200, 6),
                                 rng.uniform(-15, 15, 6), rng.uniform(-15, 15, 6), np.arange(6)])
    assert fit_offset(strangers) is None
    assert fit_offset(strangers[:1]) is None


def test_offer_samples_pair_with_own_observations_at_their_time_and_heading():
    edge = EdgeAlignment()
    for k in range(5):
        t = 10.0 + k
        # Own: the vehicle 3 m further and 2 m to the left; a car the other way beside it.
        edge.observe(t, [(0, 0.0, 160.0 + 10.0 * k + 3.0, -3.25), (0, 3.1, 160.0 + 10.0 * k, 3.0)])
        edge.offer("uav1-1", t, 0, 0.05, 160.0 + 10.0 * k, -5.25)
        edge.offer("uav1-1", t, 0, 0.05, 160.0 + 10.0 * k, -5.25)  # delivered twice: once
    edge.observe(20.0, [])
    offset = edge.estimate(20.0)
    assert offset is not None and offset.inliers == 5
    assert (offset.ds, offset.dd(180.0)) == pytest.approx((3.0, 2.0), abs=1e-9)


def biased_run(params: HandoverParams, shift_xy: tuple[float, float]):
    """An eastbound platoon on the outer lane; uav2 sees everything ``shift_xy`` (m) off."""
    topology = swarm()
    trackers = ideal_trackers(topology)
    cars = [cruise(i, 0.0, -20.0 - 25.0 * i, 520.0, EAST_LANES[1], 12.0) for i in range(6)]

    def observe(agent, t):
        seen = trackers[agent].observe(cars, t)
        if agent != "uav2":
            return seen
        return [replace(o, x=o.x + shift_xy[0], y=o.y + shift_xy[1]) for o in seen]

    times = np.round(np.arange(0.0, 75.0, FRAME_S), 6)
    run = run_in_process(topology, params, times, observe)
    return vehicle_gids(run, {a: tr.truth for a, tr in trackers.items()})


def test_a_drone_3_m_off_keeps_every_id_only_with_the_alignment():
    shift = (2.0, 3.0)  # past the lateral gate (2.1 m), not past the centreline
    aligned = biased_run(HandoverParams(), shift)
    assert all(len(ids) == 1 for ids in aligned.values()), aligned
    plain = biased_run(HandoverParams(mode="paper"), shift)
    assert sum(len(ids) > 1 for ids in plain.values()) >= 5, plain
