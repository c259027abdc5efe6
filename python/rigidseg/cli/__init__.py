"""The ``rigidseg`` command line. Each subcommand lives in ``rigidseg/cli/<name>.py``
and exposes ``add_parser(subparsers)`` and ``run(args) -> int``."""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import List, Optional

from ..errors import InputError

# Subcommand modules, in the order `rigidseg --help` lists them.
COMMANDS = ["segment", "demo", "animate", "evaluate", "view", "render", "export", "match", "remesh", "batch",
            "blender-addon"]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block): a user's mistake is one message
    naming the option, as for the errors the commands themselves raise. The subcommands'
    parsers are of the same class (argparse creates them with the parent's class)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    from .._core import __version__

    parser = _Parser(
        prog="rigidseg",
        description="Split an animated mesh into the parts that move rigidly (Arcila et al., INRIA RR-7856).",
        epilog="Run 'rigidseg COMMAND --help' for a command's options and examples.",
    )
    parser.add_argument("--version", action="version", version=f"rigidseg {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f".{name.replace('-', '_')}", __name__)
        module.add_parser(sub)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except InputError as exc:
        print(f"rigidseg: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rigidseg: interrupted; no result was written", file=sys.stderr)
        return 130

