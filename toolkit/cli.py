"""The ``sacpid`` command line: one thin function per stage.

Every subcommand takes ``--json`` and then prints one JSON document on stdout. Infinite margins
(no crossover) are written as ``null`` in JSON, since JSON has no infinity. Bad input prints a
one-line ``sacpid: error: ...`` message on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from toolkit._provenance import __version__
from toolkit.errors import ToolkitInputError

__all__ = ["COMMAND_MODULES", "build_parser", "main"]

#: Subcommand modules in ``toolkit.commands``, in the order ``sacpid --help`` lists them; each
#: has ``register(subparsers)``.
COMMAND_MODULES: tuple[str, ...] = (
    "linearize",
    "margins",
    "certify",
    "report",
    "train",
    "tune",
    "evaluate",
    "curves",
    "simulate",
    "validate",
    "demo",
)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 on bad input).

    Examples
    --------
    >>> main(["margins", "--num", "1", "--den", "1", "1", "0", "--kp", "1", "--json"])
    ... # doctest: +ELLIPSIS
    {...}
    0
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except ToolkitInputError as exc:
        print(f"sacpid: error: {exc}", file=sys.stderr)
        return 2


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sacpid`` (also used to generate the CLI reference)."""
    parser = argparse.ArgumentParser(
        prog="sacpid",
        description="Classical control analysis of legged-robot joint PID gains.",
    )
    parser.add_argument("--version", action="version", version=f"sacpid {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"toolkit.commands.{name}").register(sub)
    return parser
