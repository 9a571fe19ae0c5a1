"""One world, the ``skyrelay`` method under several handover parameter sets: what a change of
parameters does to every score, in one process on the same local tracks.

    .venv/bin/python -m bench.params --scenario merge [--duration 300] [--seed 11]
        [--pose-error none] [--misalign 0] --set provisional_wait_s=0.5 --set provisional_wait_s=1.0
    .venv/bin/python -m bench.params --trajectories A.csv --trajectories B.csv --set ''

Each ``--set NAME=VALUE,...`` is applied on top of the scenario's own parameters (an empty
``--set ''`` is the defaults); the table has, per set, HOSR, IDF1 (hindsight / online), the
share of provisional IDs corrected, decision latency p50 / p99 and the false and missed
handovers, as ``skyrelay eval`` scores them. With several ``--trajectories`` files (real
motion, drones laid out as ``eval`` lays them) each set gets a row per file and one for
all of them, HOSR over their transits pooled.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.markdown import markdown_table
from handover.params import HandoverParams
from sim_fleet.drones.pose_error import parse_pose_error
from sim_fleet.evaluation.eval_cmd import SCENARIOS
from sim_fleet.evaluation.harness import local_stage, run_method, score
from sim_fleet.world import World, WorldConfig, build_world


def parse_changes(text: str) -> dict[str, float]:
    """``NAME=VALUE,...`` as numbers, each name a handover parameter (argparse type)."""
    changes = {}
    for item in filter(None, text.split(",")):
        name, _, value = item.partition("=")
        try:
            changes[name.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r} is not NAME=NUMBER") from None
    try:
        HandoverParams.from_mapping(changes)
    except (TypeError, ValueError) as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return changes


def skyrelay_params(world: World, changes: dict[str, float]) -> HandoverParams:
    """The world's handover parameters in ``skyrelay`` mode with ``changes``, as ``eval``
    runs them (no track updates: they feed monitors, not IDs)."""
    return HandoverParams.from_mapping({**world.swarm.handover.to_mapping(), **changes,
                                        "mode": "skyrelay", "track_update_interval_s": 0.0})


def _row(label: str, s: dict) -> list[str]:
    return [label, f"{s['hosr']:.1%}", f"{s['idf1']:.1%} / {s['online_idf1']:.1%}",
            f"{s['corrected']:.1%}", f"{s['latency']['p50_s']:.2f} / {s['latency']['p99_s']:.2f}",
            f"{s['false_handovers']} / {s['missed_handovers']}", str(s["transits"])]


def _pooled(scores: list[dict]) -> list[str]:
    """HOSR over every file's transits together; the other columns as totals or means."""
    transits = sum(s["transits"] for s in scores)
    hosr = sum(s["hosr"] * s["transits"] for s in scores if s["transits"]) / max(transits, 1)
    mean_idf1 = sum(s["idf1"] for s in scores) / len(scores)
    false = sum(s["false_handovers"] for s in scores)
    missed = sum(s["missed_handovers"] for s in scores)
    return ["all files", f"{hosr:.1%}", f"{mean_idf1:.1%} (mean)", "", "", f"{false} / {missed}",
            str(transits)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", choices=SCENARIOS, default="merge")
    parser.add_argument("--trajectories", type=Path, action="append", default=[],
                        metavar="FILE.csv", help="real trajectories instead (repeat)")
    parser.add_argument("--duration", type=float, default=300.0)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--pose-error", default="none")
    parser.add_argument("--misalign", type=float, default=0.0)
    parser.add_argument("--set", dest="sets", type=parse_changes, action="append",
                        required=True, help="handover parameters NAME=VALUE,... (repeat)")
    args = parser.parse_args(argv)
    sources = args.trajectories or [None]
    worlds = [build_world(WorldConfig(scenario=args.scenario, duration_s=args.duration,
                                      seed=args.seed, misalign_m=args.misalign,
                                      trajectories=path,
                                      pose_error=parse_pose_error(args.pose_error)))
              for path in sources]
    stages = [local_stage(world) for world in worlds]
    rows = []
    for changes in args.sets:
        label = ", ".join(f"{k}={v:g}" for k, v in changes.items()) or "defaults"
        scores = [score(world, stage, run_method(world, stage, "skyrelay",
                                                 skyrelay_params(world, changes)))
                  for world, stage in zip(worlds, stages)]
        if len(scores) == 1:
            rows.append(_row(label, scores[0]))
            continue
        rows.extend(_row(f"{label}: {path.stem}", s) for path, s in zip(sources, scores))
        rows.append([f"{label}: " + cell if i == 0 else cell
                     for i, cell in enumerate(_pooled(scores))])
    where = ", ".join(p.name for p in args.trajectories) or f"{args.scenario}, {args.duration:g} s"
    print(f"{where}, seed {args.seed}, pose error {args.pose_error}, misalign {args.misalign:g} m")
    print(markdown_table([["parameters", "HOSR", "IDF1 / online", "corrected",
                           "latency p50 / p99 s", "false / missed", "transits"], *rows],
                         label_column=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
