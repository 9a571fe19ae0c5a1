"""The ``skyrelay`` command line. Each subcommand lives in its own module beside what it
drives: the onboard ones in ``agent/``, the simulation's in ``sim_fleet/``.

A command module exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``;
it is imported only when its command runs, so ``skyrelay --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from importlib.metadata import PackageNotFoundError, version

from agent.command import CliError

# (command, module, one-line help). Modules are imported lazily.
COMMANDS: tuple[tuple[str, str, str], ...] = (
    # onboard and operator
    ("agent", "agent.run_agent", "run one drone's agent: track and hand IDs over Zenoh"),
    ("detect", "agent.detect", "draw a detector's boxes on an image or video"),
    ("monitor", "agent.monitor", "show the global IDs of a swarm live"),
    ("export", "skyrelay.export_cmd", "write global trajectories as CSV, Parquet and GeoJSON"),
    ("plan", "skyrelay.plan_cmd", "lay drones over recorded traffic and write their swarm file"),
    ("replay", "skyrelay.replay_cmd",
     "run the swarm's agents on a recorded survey's videos and flight logs"),
    # simulation and evaluation
    ("demo", "sim_fleet.demo", "scripted three-drone handover, printing each handover"),
    ("eval", "sim_fleet.evaluation.eval_cmd",
     "evaluate the handover methods on a simulated or real corridor"),
    ("fleet", "sim_fleet.fleet.fleet_cmd",
     "run the simulated fleet: one agent process per drone, scored"),
    ("od", "sim_fleet.evaluation.od_cmd",
     "origin-destination matrix and travel times, against ground truth"),
    ("render-run", "sim_fleet.fleet.render_run", "the dashboard video and snapshot of a fleet run"),
    ("train-detector", "sim_fleet.render.train_detector",
     "render frames, train and export the detector"),
)


def _version() -> str:
    try:
        return version("skyrelay")
    except PackageNotFoundError:
        return "unknown"


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, str]]:
    parser = argparse.ArgumentParser(
        prog="skyrelay",
        description="Serverless multi-drone vehicle tracking with topology-aware ID handover.",
    )
    parser.add_argument("--version", action="version", version=f"skyrelay {_version()}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    for name, module, help_text in COMMANDS:
        sub = commands.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).add_arguments(sub)
        modules[name] = module
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return importlib.import_module(modules[args.command]).run(args)
    except CliError as error:
        print(f"skyrelay {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # python -m skyrelay.cli, as the fleet launcher starts its agents
    sys.exit(main())
