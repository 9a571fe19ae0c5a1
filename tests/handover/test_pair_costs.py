"""The vectorised pair costs equal the scalar reference (bench/reference_costs.py), bit for
bit, on random entries and offers: near and far in time and space, refreshed or not, some
samples after the horizon or published after it, both zones, two upstreams."""

from __future__ import annotations

import numpy as np
import pytest

from bench.reference_costs import reference_costs
from handover import matching
from handover.matching import Candidate, CandidatePool, Entry, pair_costs
from handover.messages import Offer
from handover.offers import InboundOffer, OfferSample, UpstreamView
from handover.params import HandoverParams

MODES = ("fifo", "paper", "skyrelay")
ZONES = ("eastbound", "westbound")


def random_sample(rng: np.random.Generator, t: float) -> OfferSample:
    after = float(t + rng.uniform(-1, 4)) if rng.random() < 0.3 else -np.inf
    return OfferSample(t, float(rng.uniform(100, 260)), float(rng.uniform(-0.5, 0.5)),
                       float(rng.choice([0.0, 1.0, rng.uniform(0, 20)])),
                       float(rng.uniform(-np.pi, np.pi) if rng.random() < 0.3 else 0.0), after)


def random_candidate(rng: np.random.Generator, i: int) -> Candidate:
    t_first = float(rng.uniform(80, 110))
    times = t_first + np.sort(rng.choice(np.arange(0.0, 60.0, 0.5), rng.integers(1, 8),
                                         replace=False))
    samples = [random_sample(rng, float(t)) for t in times]
    offer = InboundOffer(f"uav1-{i}", str(rng.choice(ZONES)), t_first, samples)
    return Candidate(str(rng.choice(["uav1", "uav3"])), offer)


def random_entry(rng: np.random.Generator, i: int) -> Entry:
    heading = None if rng.random() < 0.2 else float(rng.uniform(-0.5, 0.5))
    speed = None if rng.random() < 0.1 else float(rng.uniform(0, 20))
    upstreams = ("uav1", "uav3") if rng.random() < 0.5 else ("uav1",)
    zone = str(rng.choice(ZONES))
    return Entry(i, float(rng.uniform(90, 130)), float(rng.uniform(120, 240)),
                 float(rng.uniform(-0.5, 0.5)), zone, heading, speed,
                 1 if zone == "eastbound" else -1, upstreams)


@pytest.mark.parametrize("prefilter_min_offers", [0, 10**9], ids=["prefiltered", "all"])
@pytest.mark.parametrize("mode", MODES)
def test_vectorised_costs_equal_the_scalar_reference(mode, prefilter_min_offers, monkeypatch):
    # The pre-filter only spares work: with it on every table or on none, the same costs.
    monkeypatch.setattr(matching, "PREFILTER_MIN_OFFERS", prefilter_min_offers)
    # Wide gates, so that many pairs pass and their costs are compared, not only the infs.
    params = HandoverParams(mode=mode, lateral_gate=0.6, cos_direction_min=0.0,
                            longitudinal_gate_m=80.0, time_gate_s=6.0)
    finite = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        candidates = [random_candidate(rng, i) for i in range(int(rng.integers(0, 60)))]
        entries = [random_entry(rng, i) for i in range(int(rng.integers(1, 5)))]
        horizon = float(rng.uniform(95, 150))
        expected = reference_costs(entries, candidates, params, horizon)
        got = pair_costs(entries, CandidatePool.of(candidates), params, horizon)
        np.testing.assert_array_equal(got, expected, err_msg=f"seed {seed}")
        finite += int(np.isfinite(expected).sum())
    assert finite > 100


@pytest.mark.parametrize("seed", range(5))
def test_an_upstream_views_columns_follow_its_offers_through_evictions_and_takes(seed):
    """The view's table mirrors its offers while old samples and offers are evicted, offers
    are taken and pruned, and the table is compacted."""
    rng = np.random.default_rng(seed)
    view = UpstreamView("uav1", "uav2", max_offers=12, max_samples=4)
    params = HandoverParams(lateral_gate=0.6, longitudinal_gate_m=80.0)
    for seq in range(1, 400):
        gid = f"uav1-{rng.integers(0, 30)}"
        t = float(np.round(seq * 0.25 + rng.uniform(-2, 0), 2))
        view.ingest_offer(Offer("uav1", "uav2", seq, gid, str(rng.choice(ZONES)),
                                t - 1.0, t, float(rng.uniform(100, 260)),
                                float(rng.uniform(-0.5, 0.5)), float(rng.uniform(0, 20)), 0.0))
        if rng.random() < 0.1 and view.offers:
            view.take(str(rng.choice(list(view.offers))), t)
        view.prune(t, keep_s=20.0)
        if seq % 25 == 0:
            entries = [random_entry(rng, i) for i in range(3)]
            listed = [Candidate("uav1", offer) for offer in view.offers.values()]
            horizon = t + float(rng.uniform(-3, 3))
            np.testing.assert_array_equal(
                pair_costs(entries, CandidatePool.of_views([view]), params, horizon),
                reference_costs(entries, listed, params, horizon))
            assert [CandidatePool.of_views([view])[j].offer for j in range(len(listed))] == \
                [c.offer for c in listed]


def test_an_entry_between_two_samples_is_read_off_the_line_joining_them():
    """A young track's first sample carries a speed far off (6 m/s for 17): extrapolated
    from it, the vehicle would be 7 m short and 2.6 m aside of the entry, past both terms'
    worth of a new ID; between its samples it lies where the entry is."""
    params = HandoverParams(mode="skyrelay")
    samples = [OfferSample(34.2, 86.3, 10.2 / 14, 6.4, 0.0),
               OfferSample(35.2, 103.7, 15.7 / 14, 18.3, 0.0)]
    offer = InboundOffer("uav1-38", "eastbound", 34.2, samples)
    entry = Entry(1, 34.7, 95.0, 12.95 / 14, "eastbound", 0.0, 16.0, 1, ("uav1",))
    cost = pair_costs([entry], CandidatePool.of([Candidate("uav1", offer)]), params, 36.0)[0, 0]
    assert cost < 0.05
    alone = InboundOffer("uav1-38", "eastbound", 34.2, samples[:1])  # nothing after the entry
    extrapolated = pair_costs([entry], CandidatePool.of([Candidate("uav1", alone)]), params,
                              36.0)[0, 0]
    assert extrapolated > params.new_id_cost
