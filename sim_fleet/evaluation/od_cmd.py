"""``skyrelay od``: origin-destination matrix and travel times, the pipeline against the truth.

    skyrelay od --scenario merge --duration 300 --json od.json --plots docs/od
    skyrelay od RUN_DIR                                  # a `skyrelay fleet --work` folder

From a world (``--scenario``, repeatable: one regime each) the handover methods of
``--methods`` run in process on the same local tracks (``sim_fleet.evaluation.harness``); from a run
folder the agents' own output is the method ``fleet``, and the methods of ``--methods`` run
in process on the rebuilt world beside it. Each is turned into global trajectories and trips
(``analysis.od``: gates, trips and their rules) and compared with the same computed from the
ground truth: the OD error is the sum over OD cells of |trips - true trips|. Without
handover (``none``) an ID never leaves its drone, so only trips inside one drone's footprint
(here: the side road to the east end and back, under uav3) can be counted.

``--plots DIR`` writes ``hosr_by_regime.png``, ``latency_histogram.png`` and, on a corridor,
``time_space.png`` (the last method's global trajectories of the last regime along its road).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from agent.command import CliError
from sim_fleet.evaluation.eval_cmd import SCENARIOS, add_pose_error_arguments, pose_error

NAME = "od"
HELP = "origin-destination matrix and travel times, against ground truth and baselines"
DEFAULT_METHODS = "none,paper,skyrelay"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", nargs="?", type=Path,
                        help="a fleet run folder (skyrelay fleet --work DIR); else a world")
    parser.add_argument("--scenario", action="append", choices=SCENARIOS,
                        help="traffic regime (repeatable; default merge)")
    parser.add_argument("--duration", type=float, default=120.0, metavar="S",
                        help="seconds of traffic (default 120)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--drones", type=int, default=None,
                        help="default: 3 along a corridor, as the map's roads need on a network")
    parser.add_argument("--overlap", type=float, default=None, metavar="M",
                        help="footprint overlap, m (default: 50 along a corridor, 30 on a network)")
    parser.add_argument("--misalign", type=float, default=0.0, metavar="M")
    add_pose_error_arguments(parser)
    parser.add_argument("--methods", default=DEFAULT_METHODS,
                        help=f"in-process methods, comma separated (default {DEFAULT_METHODS}; "
                        "'' for none beside a run folder)")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the results as JSON")
    parser.add_argument("--plots", type=Path, metavar="DIR", help="write the PNG plots")


def _methods(text: str) -> tuple[str, ...]:
    from sim_fleet.evaluation.harness import METHODS

    methods = tuple(m for m in text.split(",") if m)
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise CliError(f"--methods: unknown {bad[0]!r}; choose from {', '.join(METHODS)}")
    return methods


def analyse(world, runs: dict, name: str) -> tuple[dict, dict]:
    """The OD of the truth and of each method on one world. ``runs[method]``: its
    ``(MethodResult, LocalStage)``. Returns the report and, for plots, each method's global
    trajectories and handover latencies."""
    from analysis.global_tracks import global_trajectories
    from analysis.od import od_error, od_gates, od_summary, trips
    from sim_fleet.evaluation.analysis_inputs import stage_rows, truth_rows
    from sim_fleet.evaluation.harness import nan_to_none, score

    swarm = world.swarm
    truth = global_trajectories(truth_rows(world.truth, swarm), swarm)
    gates = od_gates(truth, swarm)
    truth_od = od_summary(trips(truth, swarm, gates), gates)
    report = {"scenario": name, "gates": [g.name for g in gates], "truth": truth_od,
              "methods": {}}
    extra = {"trajectories": {}, "latencies": {}}
    for method, (result, stage) in runs.items():
        est = global_trajectories(stage_rows(stage.tracks, result.gids), swarm)
        od = od_summary(trips(est, swarm, gates), gates)
        metrics = score(world, stage, result)
        report["methods"][method] = {
            "od": od, "error": od_error(od, truth_od), "hosr": nan_to_none(metrics["hosr"]),
            "handovers": metrics["handovers"], "latency": nan_to_none(metrics["latency"])}
        extra["trajectories"][method] = est
        extra["latencies"][method] = [a.t_decided - a.t_entry for items in
                                      result.assignments.values() for a in items
                                      if a.upstream is not None]
    return report, extra


def _world_config(args, scenario: str):
    from sim_fleet.world import WorldConfig

    try:
        return WorldConfig(scenario=scenario, duration_s=args.duration, seed=args.seed,
                           drones=args.drones, overlap_m=args.overlap, misalign_m=args.misalign,
                           pose_error=pose_error(args))
    except ValueError as e:
        raise CliError(str(e)) from e


def _in_process(world, methods):
    from sim_fleet.evaluation.harness import local_stage, run_method

    stage = local_stage(world)
    return {m: (run_method(world, stage, m), stage) for m in methods}


def _from_run(args, methods):
    from sim_fleet.fleet.run_dir import open_run
    from sim_fleet.evaluation.harness import MethodResult
    from sim_fleet.fleet.fleet_results import tracks_stage

    run = open_run(args.run_dir)
    world = run.build_world()
    fleet = MethodResult("fleet", run.output.all_gids(), run.output.all_assignments())
    runs = {"fleet": (fleet, tracks_stage(world, run.tracks)), **_in_process(world, methods)}
    return world, runs, str(run.manifest["scenario"])


def table(report: dict) -> list[str]:
    truth = report["truth"]
    lines = [f"{report['scenario']}: gates {', '.join(report['gates'])}",
             f"{'':10} {'trips':>6} {'>1 drone':>9} {'OD error':>14} {'1 end lost':>11} "
             f"{'HOSR':>7}",
             f"{'truth':<10} {truth['trips']:>6} {truth['multi_drone_trips']:>9} {'':>14} "
             f"{truth['one_end_unknown']:>11} {'':>7}"]
    for method, m in report["methods"].items():
        od, err = m["od"], m["error"]
        share = "n/a" if err["error_share"] is None else f"{100 * err['error_share']:.1f} %"
        hosr = "n/a" if m["hosr"] is None else f"{100 * m['hosr']:.1f} %"
        lines.append(f"{method:<10} {od['trips']:>6} {od['multi_drone_trips']:>9} "
                     f"{err['abs_error']:>4} ({share:>7}) {od['one_end_unknown']:>11} {hosr:>7}")
    lines += ["", "OD matrix (trips), truth / " + " / ".join(report["methods"]) + ":"]
    for o in report["gates"]:
        cells = [f"{d}: " + "/".join(str(x["matrix"][o][d]) for x in (
            truth, *(m["od"] for m in report["methods"].values())))
            for d in report["gates"] if d != o]
        lines.append(f"  from {o:<16} " + "   ".join(cells))
    sources = {"truth": truth, **{k: m["od"] for k, m in report["methods"].items()}}
    lines += ["", "travel time (s) and mean speed (km/h) per OD pair and lane changes:",
              f"{'origin -> destination':<34} {'lanes':>5} " + " ".join(
                  f"{name[:15]:>15}" for name in sources)]
    for row in truth["pairs"]:
        key = (row["origin"], row["destination"], row["lane_changes"])
        cells = []
        for od in sources.values():
            p = next((p for p in od["pairs"]
                      if (p["origin"], p["destination"], p["lane_changes"]) == key), None)
            cells.append(f"{'-':>15}" if p is None else
                         f"{p['trips']:>3} {p['travel_time_s']:>5.1f} {p['mean_speed_kmh']:>5.1f}")
        lines.append(f"{row['origin'] + ' -> ' + row['destination']:<34} "
                     f"{row['lane_changes']:>5} " + " ".join(cells))
    return lines


def write_plots(directory: Path, reports: list[dict], extras: list[dict], world) -> list[Path]:
    import matplotlib.pyplot as plt

    from analysis.od import footprint_spans
    from analysis.plots import hosr_by_regime, latency_histogram, time_space

    directory.mkdir(parents=True, exist_ok=True)
    last, extra = reports[-1], extras[-1]
    method = list(extra["trajectories"])[-1]
    figures = {}
    if world.swarm.roads.single is not None:  # one road to measure positions along
        figures["time_space.png"] = time_space(
            extra["trajectories"][method], footprint_spans(world.swarm),
            f"{last['scenario']}: global trajectories ({method}), drone footprints shaded")
    figures |= {
        "hosr_by_regime.png": hosr_by_regime(
            {r["scenario"]: {m: v["hosr"] for m, v in r["methods"].items()} for r in reports},
            "HOSR by method and traffic regime"),
        "latency_histogram.png": latency_histogram(
            {m: v for m, v in extra["latencies"].items() if v},
            f"{last['scenario']}: handover latency"),
    }
    paths = []
    for name, fig in figures.items():
        fig.savefig(directory / name)
        plt.close(fig)
        paths.append(directory / name)
    return paths


def run(args: argparse.Namespace) -> int:
    from sim_fleet.world import build_world

    methods = _methods(args.methods)
    reports, extras = [], []
    if args.run_dir is not None:
        if args.scenario:
            raise CliError("give a run folder or --scenario, not both")
        worlds = [_from_run(args, methods)]
    else:
        if not methods:
            raise CliError("--methods is empty: nothing to compare with the truth")
        worlds = []
        for scenario in args.scenario or ["merge"]:
            world = build_world(_world_config(args, scenario))
            worlds.append((world, _in_process(world, methods), scenario))
    for world, runs, name in worlds:
        report, extra = analyse(world, runs, name)
        reports.append(report)
        extras.append(extra)
        print("\n".join(table(report)) + "\n")
    settings = {"duration_s": worlds[-1][0].config.duration_s, "seed": worlds[-1][0].config.seed,
                "drones": len(worlds[-1][0].swarm.agents)}
    if args.json:
        args.json.write_text(json.dumps({"settings": settings, "regimes": reports}, indent=1)
                             + "\n", encoding="utf-8")
    if args.plots:
        write_plots(args.plots, reports, extras, worlds[-1][0])
    return 0
