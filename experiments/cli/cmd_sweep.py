"""``hipsim sweep``: run a study over a grid of seeds, noise levels, friction laws, controllers.

    hipsim sweep SPEC.toml --out DIR [--executor local|ray] [--address ADDR] [--num-cpus N]
                 [--force] [--retry-failed] [--max-points N] [--no-report]

SPEC.toml names the axes, the stages and the outputs (``docs/sweep.md``); a built-in spec is
named ``builtin:NAME`` (``experiments/sweep/specs/NAME.toml``). DIR gets one Parquet part
per finished point, ``results.parquet`` (one row per point), ``summary.md`` and ``plots/``
(:mod:`experiments.sweep.store`). Running the same spec into the same DIR again resumes:
finished points are skipped, and ``--max-points N`` runs only the first N pending points
(a trial of a large study, or one slice of it). ``--executor ray`` starts a local Ray
cluster, or joins the one at ``--address`` (e.g. ``ray://head:10001`` or ``auto``). Exit
status 0 when every point finished ok, 1 when some points were recorded with an error, 2 on
bad input (before any task runs).
"""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "sweep"
HELP = "run a sweep spec (grids of seeds, noise, friction laws, controllers) locally or on Ray"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="the sweep spec (TOML), or builtin:NAME")
    p.add_argument("--out", required=True, type=Path, help="output folder (resumed if it "
                   "holds this spec's results)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: in this process (default); ray: a Ray cluster")
    p.add_argument("--address", default=None,
                   help="with --executor ray: join this cluster (HOST:PORT, ray://HOST:PORT, "
                        "auto) instead of starting a local one")
    p.add_argument("--num-cpus", type=int, default=None,
                   help="CPUs of the local Ray cluster started here (default: all)")
    p.add_argument("--force", action="store_true",
                   help="discard another spec's results in --out")
    p.add_argument("--retry-failed", action="store_true",
                   help="run again the points recorded with an error")
    p.add_argument("--max-points", type=int, default=None, metavar="N",
                   help="run only the first N pending points now (a trial run; the next run "
                        "resumes the rest)")
    p.add_argument("--no-report", action="store_true", help="skip summary.md and the plots")


def run(args: argparse.Namespace) -> int:
    from experiments.sweep.runner import run_sweep
    from experiments.sweep.spec import builtin_spec_path

    if args.num_cpus is not None and (args.num_cpus < 1 or args.executor != "ray"
                                      or args.address is not None):
        raise ValueError("--num-cpus: an integer >= 1, with --executor ray and no --address")
    spec = args.spec
    if spec.startswith("builtin:"):
        spec = builtin_spec_path(spec[len("builtin:"):])
    quiet = bool(getattr(args, "quiet", False))  # hipsim -q: no status lines, no bar
    res = run_sweep(spec, args.out, executor=args.executor, address=args.address,
                    force=args.force, retry_failed=args.retry_failed, num_cpus=args.num_cpus,
                    report=not args.no_report, progress=not quiet,
                    max_points=args.max_points,
                    say=(lambda _line: None) if quiet else None)
    return 1 if res.n_error else 0
