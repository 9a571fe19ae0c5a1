"""The ``skyrelay`` command line. Each subcommand lives in its own module."""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import PackageNotFoundError, version


def _version() -> str:
    try:
        return version("skyrelay")
    except PackageNotFoundError:
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="skyrelay",
        description="Serverless multi-drone vehicle tracking with topology-aware ID handover.",
    )
    parser.add_argument("--version", action="version", version=f"skyrelay {_version()}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo = commands.add_parser("demo", help="scripted three-drone handover, printing each handover")
    demo.add_argument("--duration", type=float, default=50.0, help="seconds of traffic")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "demo":
        from agent import demo

        return demo.main(duration_s=args.duration)
    parser.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())
