"""Start-up latency of the ``hipsim`` command line: ``--help`` of the CLI and of every command.

Each measurement is a fresh child process (``python -m experiments.cli ...``), timed from
spawn to exit, best of ``--repeat``; the baseline, in the same run, is the bare interpreter
(``python -c pass``) and the interpreter importing JAX (what every ``--help`` cost before the
parser became lazy). The table prints the wall time, the time above the bare interpreter,
and the ratio to the JAX import; the must-reach of issue 20 is ``--help`` under 1 s wall.
A last check runs ``build_parser()`` in a child and lists the heavy modules it imported
(none expected: jax, numpy, scipy, matplotlib, ident, ctrl).

    python benchmarks/bench_startup.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("jax", "numpy", "scipy", "matplotlib", "ident", "ctrl", "optax", "tqdm", "yaml")


def _commands() -> list[str]:
    sys.path.insert(0, str(ROOT))
    from experiments.cli.app import command_names

    return command_names()


def _time(argv: list[str], repeat: int) -> float:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, *argv], cwd=ROOT, env=env, capture_output=True,
                           text=True)
        dt = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"{' '.join(argv)}: exit {r.returncode}\n{r.stderr}")
        best = min(best, dt)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per entry, best kept (default 5)")
    args = ap.parse_args(argv)
    bare = _time(["-c", "pass"], args.repeat)
    jax_import = _time(["-c", "import jax"], args.repeat)
    print(f"hipsim start-up, best of {args.repeat} child processes ({os.cpu_count()} CPUs, "
          f"{time.strftime('%Y-%m-%d %H:%M')}, load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())})")
    print(f"baseline: bare interpreter {bare:.3f} s; interpreter + import jax {jax_import:.3f} s")
    print(f"{'command':<34} {'wall [s]':>9} {'above bare':>11} {'/ import jax':>13} {'< 1 s':>6}")
    rows = [["--help"]] + [[c, "--help"] for c in _commands()] + [["--version"]]
    worst = 0.0
    for extra in rows:
        t = _time(["-m", "experiments.cli", *extra], args.repeat)
        worst = max(worst, t)
        print(f"{'hipsim ' + ' '.join(extra):<34} {t:9.3f} {t - bare:11.3f} "
              f"{t / jax_import:13.2f} {'yes' if t < 1.0 else 'NO':>6}")
    code = ("import sys; from experiments.cli.app import build_parser; build_parser(); "
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    heavy = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                           text=True, check=True).stdout.strip()
    print(f"heavy modules imported by build_parser(): {heavy or 'none'}")
    print(f"slowest: {worst:.3f} s wall ({'meets' if worst < 1.0 else 'MISSES'} the 1 s target; "
          f"{worst - bare:.3f} s above the bare interpreter)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
