"""The ``skyrelay`` command line. Each subcommand lives in its own module under ``agent/``.

A command module exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``;
it is imported only when its command runs, so ``skyrelay --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from importlib.metadata import PackageNotFoundError, version

# (command, module, one-line help). Modules are imported lazily.
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("demo", "agent.demo", "scripted three-drone handover, printing each handover"),
    ("eval", "agent.eval_cmd", "evaluate the handover methods on a simulated or real corridor"),
    ("train-detector", "agent.train_detector", "render frames, train and export the detector"),
    ("detect", "agent.detect", "draw a detector's boxes on an image or video"),
    ("agent", "agent.run_agent", "run one drone's agent: track and hand IDs over Zenoh"),
    ("fleet", "agent.fleet", "run the simulated fleet: one agent process per drone, scored"),
    ("monitor", "agent.monitor", "show the global IDs of a swarm live"),
    ("export", "agent.export_cmd", "write global trajectories as CSV, Parquet and GeoJSON"),
    ("od", "agent.od_cmd", "origin-destination matrix and travel times, against ground truth"),
    ("render-run", "agent.render_run", "the dashboard video and snapshot of a fleet run"),
)


class CliError(Exception):
    """A bad argument or unreadable input: printed as one line, exit code 2."""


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


if __name__ == "__main__":
    # ``python -m agent.cli`` runs this file as __main__: go through the package module, so
    # that the commands' CliError is the class caught in main().
    from agent.cli import main as package_main

    sys.exit(package_main())
