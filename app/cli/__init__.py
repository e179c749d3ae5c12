"""Command-line interface: one module per sub-command, each with ``register(subparsers)``.

Exit codes: 0 success, 2 bad input (one-line message on stderr), 3 no route.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# Each module registers its own sub-commands; keep this list in the order of the help text.
COMMAND_MODULES: tuple[str, ...] = (
    "app.cli.route",
    "app.cli.contract",
    "app.cli.token",
    "app.cli.service",
    "app.cli.fly",
)


class CliError(Exception):
    """Bad input on the command line: printed as one line, exit status 2."""


def add_vertiport_arguments(p: argparse.ArgumentParser) -> None:
    """``--from`` and ``--to``: the origin and destination vertiport ids (args.origin, args.destination)."""
    p.add_argument("--from", dest="origin", required=True, help="origin vertiport id")
    p.add_argument("--to", dest="destination", required=True, help="destination vertiport id")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m app", description="UAM strategic deconfliction service")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
