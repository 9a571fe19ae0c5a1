"""Golden global IDs: refactoring the handover core, the local stage or the protocol must not
change a single ID that a fixed seed of each scenario gives.

The files under ``golden_ids/`` were recorded from the code before the refactoring began
(``python tests/sim_fleet/test_golden_ids.py --record``). A change that is meant to alter IDs
(a new rule, a tuned parameter) records them again, and its commit says why.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from sim_fleet.drones.pose_error import PoseErrorParams
from sim_fleet.evaluation.harness import evaluate
from sim_fleet.world import WorldConfig, build_world

GOLDEN_DIR = Path(__file__).parent / "golden_ids"
SCENARIOS = ("free-flow", "congestion", "overtaking", "merge")
ENGINE_METHODS = ("fifo", "paper", "skyrelay")
SEED, DURATION_S = 7, 90.0


def global_ids(scenario: str) -> dict:
    """Per method and agent, each local track's global ID, with the scores for a reader;
    recorded with exact poses (the drones' pose errors off)."""
    world = build_world(WorldConfig(scenario=scenario, duration_s=DURATION_S, seed=SEED,
                                    drones=3, overlap_m=50.0, pose_error=PoseErrorParams.none()))
    results = evaluate(world, ENGINE_METHODS)
    return {
        "scenario": scenario, "seed": SEED, "duration_s": DURATION_S,
        "scores": {m: {"hosr": round(r.metrics["hosr"], 4), "idf1": round(r.metrics["idf1"], 4)}
                   for m, r in results.items()},
        "gids": {m: {agent: {str(local): gid for local, gid in sorted(ids.items())}
                     for agent, ids in sorted(r.gids.items())}
                 for m, r in results.items()},
    }


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_a_fixed_seed_gives_the_recorded_global_ids(scenario):
    golden = json.loads((GOLDEN_DIR / f"{scenario}.json").read_text())
    now = global_ids(scenario)
    for method in ENGINE_METHODS:
        for agent, ids in golden["gids"][method].items():
            changed = {local: (gid, now["gids"][method][agent].get(local))
                       for local, gid in ids.items()
                       if now["gids"][method][agent].get(local) != gid}
            assert not changed, f"{scenario} {method} {agent}: local -> (golden, now) {changed}"
            assert now["gids"][method][agent].keys() == ids.keys(), (scenario, method, agent)
    assert now["scores"] == golden["scores"]


def record() -> None:
    GOLDEN_DIR.mkdir(exist_ok=True)
    for scenario in SCENARIOS:
        ids = global_ids(scenario)
        (GOLDEN_DIR / f"{scenario}.json").write_text(json.dumps(ids, indent=0) + "\n")
        print(scenario, ids["scores"])


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python tests/sim_fleet/test_golden_ids.py --record")
    record()
