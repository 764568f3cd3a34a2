"""The ``hipsim`` command line.

Each subcommand lives in its own module ``experiments/cli/cmd_*.py`` exposing ``NAME``,
``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; register it in ``_COMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

_COMMANDS = [
    "experiments.cli.cmd_repro",
    "experiments.cli.cmd_generate",
    "experiments.cli.cmd_compare",
    "experiments.cli.cmd_identify",
    "experiments.cli.cmd_export",
    "experiments.cli.cmd_pipeline",
]


class CLIError(Exception):
    """A user-facing error: printed as 'hipsim: error: ...' with exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hipsim",
        description="Friction identification and control of the 2(3PUS+S) hip-joint simulator.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for modname in _COMMANDS:
        mod = importlib.import_module(modname)
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    from ident.core.runtime import enable_compile_cache

    enable_compile_cache()  # compiled programs are reused across runs (HIPSIM_COMPILE_CACHE)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (CLIError, ValueError, FileNotFoundError, FileExistsError) as err:
        print(f"hipsim {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
