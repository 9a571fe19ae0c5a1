"""The overlap alignments count no offer sample of a taken vehicle past the later of its
decision's horizon and ``claimed_samples_s`` past its entry: the upstream refreshes a claimed
vehicle until then, and after that only until the claim reaches it, so whether later samples
come depends on the network. Decided early (``first_horizon_s = 0.5``), a claim often reaches
the upstream while the vehicle is still in the overlap: before this rule, a delayed network
gave uav3 one more pair than the in-process run, and another cost for the same ID. With the
refresh window the same holds for the samples up to ``claimed_samples_s`` past the entry,
which an early decision's claim would otherwise have cut off as the network pleased."""

from __future__ import annotations

import numpy as np
import pytest

from handover.params import HandoverParams
from protocol.memory_bus import InMemoryNetwork

from test_alignment import biased_run


@pytest.mark.parametrize("claimed_samples_s", [0.0, 3.0])
@pytest.mark.parametrize("seed", [1, 2])
def test_decided_early_with_a_drone_off_the_costs_do_not_depend_on_the_network(
        seed, claimed_samples_s):
    params = HandoverParams(first_horizon_s=0.5, claimed_samples_s=claimed_samples_s)
    network = InMemoryNetwork(delay_s=0.5, jitter_s=1.0, duplicate_prob=0.3, reorder=True,
                              rng=np.random.default_rng(seed))
    ids, run = biased_run(params, (1.0, 1.5), 2.5, both_ways=True)
    delayed_ids, delayed = biased_run(params, (1.0, 1.5), 2.5, network, both_ways=True)
    assert delayed_ids == ids

    def costs(swarm_run):
        return {a: sorted((x.local_id, x.gid, round(x.cost, 9)) for x in items)
                for a, items in swarm_run.assignments.items()}

    assert costs(delayed) == costs(run)
