"""The ``sfdeploy`` command: parses arguments, calls the library, prints.

Every subcommand lives in its own module with ``register(subparsers)``; a
user-facing error (:class:`~sfdeploy.errors.SfdeployError`) ends the command
with ``error: <one line>`` on stderr and exit code 2; an interrupt (Ctrl-C, and during
``fly`` SIGTERM and SIGHUP) with 128 + the signal number (130 for Ctrl-C).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys

from .. import __version__
from ..errors import SfdeployError

COMMAND_MODULES = ("fly", "evaluate", "policy", "vehicle", "calibrate", "sim_server", "firmware", "train", "model", "simulate_log", "export", "px4_sim", "sweep")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sfdeploy", description="Deploy SimpleFlight quadrotor policies: calibrate, check, train, fly.")
    parser.add_argument("--version", action="version", version=f"sfdeploy {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f".{name}", __package__).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except SfdeployError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM / SIGHUP during `fly` (sfdeploy.flight.interrupts)
        code = getattr(e, "exit_code", 130)
        by = "" if code == 130 else f" by {signal.Signals(code - 128).name}"
        print(f"error: interrupted{by}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
