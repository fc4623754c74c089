"""The ``hiball`` command line. Each sub-command lives in :mod:`hiball.commands` as a module with
``add_parser(subparsers)`` (which sets ``func``) — one file per command."""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__

#: Sub-command modules, in the order ``hiball --help`` lists them.
COMMANDS = ["lab", "simulate", "demo", "serve", "replay", "cib_device", "calibrate", "tune", "analyze", "coupon", "report", "site"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hiball", description="The HiBall wide-area optical tracker, in simulation.")
    parser.add_argument("--version", action="version", version=f"hiball {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"hiball.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as e:  # our exceptions subclass these; the message names the input
        print(f"hiball {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
