"""The overlap alignments count no offer sample of a taken vehicle past the horizon it was
taken at: the upstream stops refreshing a vehicle once the claim reaches it, so whether such
samples come depends on the network. Decided early (``first_horizon_s = 0.5``), a claim often
reaches the upstream while the vehicle is still in the overlap: before this rule, a delayed
network gave uav3 one more pair than the in-process run, and another cost for the same ID."""

from __future__ import annotations

import numpy as np
import pytest

from handover.params import HandoverParams
from protocol.memory_bus import InMemoryNetwork

from test_alignment import biased_run


@pytest.mark.parametrize("seed", [1, 2])
def test_decided_early_with_a_drone_off_the_costs_do_not_depend_on_the_network(seed):
    params = HandoverParams(first_horizon_s=0.5)
    network = InMemoryNetwork(delay_s=0.5, jitter_s=1.0, duplicate_prob=0.3, reorder=True,
                              rng=np.random.default_rng(seed))
    ids, run = biased_run(params, (1.0, 1.5), 2.5, both_ways=True)
    delayed_ids, delayed = biased_run(params, (1.0, 1.5), 2.5, network, both_ways=True)
    assert delayed_ids == ids

    def costs(swarm_run):
        return {a: sorted((x.local_id, x.gid, round(x.cost, 9)) for x in items)
                for a, items in swarm_run.assignments.items()}

    assert costs(delayed) == costs(run)
