"""``hipsim pipeline``: the main job on the shipped defaults (or a TOML config).

Generates a synthetic ISO 14242-1 log from the simulated rig, identifies the friction and
inertial parameters (least squares and the differentiable optax path), exports them and the
feedforward table, compares every controller variant on the rig with the uncertainty batch,
and writes ``report.md`` whose first lines state the headline numbers.
"""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "pipeline"
HELP = "the whole story: generate a log, identify, export, compare controllers, report"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None,
                   help="TOML file overriding the defaults (tables and keys: --print-config; "
                   "unknown keys are an error; examples with every key explained: "
                   "default.toml, quick.toml, precise-reversals.toml in the installed "
                   "package's experiments/configs/)")
    p.add_argument("--out", type=Path, default=Path("hipsim-run"),
                   help="run directory (default ./hipsim-run)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing pipeline run directory")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (none either when stderr is not a terminal)")
    p.add_argument("--print-config", action="store_true",
                   help="print the effective configuration as TOML (what --config reads) and "
                        "exit")


def stdout_is_data(args: argparse.Namespace) -> bool:
    """``--print-config`` puts the configuration on stdout (``hipsim -q`` leaves it there)."""
    return bool(args.print_config)


def run(args: argparse.Namespace) -> int:
    import sys

    from experiments.cli.config import config_to_toml, load_config
    from experiments.cli.pipeline import check_target, run_pipeline

    cfg = load_config(args.config)
    if args.print_config:
        sys.stdout.write(config_to_toml(cfg))
        return 0
    check_target(args.out, args.force)  # before anything runs
    run_pipeline(cfg, args.out, force=args.force,
                 source=str(args.config) if args.config else "<defaults>",
                 progress=not args.no_progress and sys.stderr.isatty())
    return 0
