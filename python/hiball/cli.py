"""The ``hiball`` command line. Each sub-command lives in :mod:`hiball.commands` as a module with
``add_parser(subparsers)`` (which sets ``func``) — one file per command.

Every command keeps one contract, enforced here:

- a bad argument, input file or output folder fails before any work starts, and every failure
  (a usage error, or an error from the package naming its input) is exactly one line on stderr,
  ``hiball CMD: error: …``, with exit status 2;
- Ctrl-C stops a command with the one line ``hiball CMD: interrupted`` and exit status 130
  (the servers, ``serve`` and ``cib-device``, for which Ctrl-C is the way to stop, print their
  summary instead and exit 0);
- a closed pipe (``hiball lab --json | head -c 10``) ends the command quietly, exit status 141
  (128 + SIGPIPE, what a shell reports for a program the signal ended);
- never a traceback (a defect in the program itself is one line too, exit status 1; set
  ``HIBALL_TRACEBACK=1`` to see where it happened).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from . import __version__

#: Sub-command modules, in the order ``hiball --help`` lists them.
COMMANDS = ["lab", "simulate", "demo", "serve", "replay", "survey", "smooth", "cib_device", "calibrate", "tune", "analyze", "coupon", "report", "site"]

#: Exit statuses of the contract.
EXIT_ERROR = 2
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141


def one_line(text: object) -> str:
    """``text`` on one line: inner line breaks become ``; ``."""
    return "; ".join(part.strip() for part in str(text).splitlines() if part.strip())


class Parser(argparse.ArgumentParser):
    """argparse with the contract's error format: one line ``PROG: error: MESSAGE (see PROG
    --help)`` and exit status 2, instead of the usage block followed by the error."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_ERROR, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="hiball", description="The HiBall wide-area optical tracker, in simulation.")
    parser.add_argument("--version", action="version", version=f"hiball {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        importlib.import_module(f"hiball.commands.{name}").add_parser(sub)
    return parser


def _command_name(argv: list[str]) -> str:
    """``hiball CMD`` for messages, from the arguments alone (works before parsing finished)."""
    for a in argv:
        if not a.startswith("-"):
            return f"hiball {a}"
    return "hiball"


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's last flush cannot fail on a closed pipe."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = _command_name(argv)
    try:
        parser = build_parser()
        args, extra = parser.parse_known_args(argv)
        prog = f"hiball {args.command}"
        if extra:  # said by the sub-command's parser, so the line names the command
            sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
            sub.choices[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
        status = int(args.func(args) or 0)
        sys.stdout.flush()
        return status
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_BROKEN_PIPE
    except (ValueError, OSError) as e:  # our exceptions subclass these; the message names the input
        print(f"{prog}: error: {one_line(e)}", file=sys.stderr, flush=True)
        return EXIT_ERROR
    except Exception as e:  # a defect in the program, not in the input: still one line
        if os.environ.get("HIBALL_TRACEBACK"):
            raise
        print(f"{prog}: error: internal error ({type(e).__name__}: {one_line(e)}); HIBALL_TRACEBACK=1 shows where", file=sys.stderr, flush=True)
        return 1


if __name__ == "__main__":
    sys.exit(main())
