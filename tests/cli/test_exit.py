"""The command's process ends without the interpreter's teardown (``app.exit_now``), but with
everything the teardown does that has effects: buffered output reaches its pipe, the other
threads' work ends (a warm-up compile in flight is finished and cached), the ``atexit``
handlers run, and the status is the command's.

issue 20: freeing the programs and caches at exit took 0.4-0.7 s of every command
(``benchmarks/bench_pipeline.py`` times the commands with it).
"""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

_SCRIPT = r"""
import atexit, sys, time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
import jax.numpy as jnp  # JAX loaded: its own exit handler is left out
from experiments.cli.app import exit_now

assert float(jnp.sum(jnp.arange(4.0))) == 6.0
out = Path(sys.argv[1])
atexit.register(lambda: (out / "atexit.txt").write_text("ran"))
pool = ThreadPoolExecutor(1)  # left running, as the warm-up lanes are

def slow_work():
    time.sleep(0.5)
    (out / "thread.txt").write_text("finished")

pool.submit(slow_work)
sys.stdout.write("x" * 200_000)  # buffered: a pipe is not a terminal
sys.stderr.write("to stderr")
exit_now(3)
print("not reached")
"""


def test_exit_now_flushes_joins_runs_atexit_and_keeps_the_status(tmp_path):
    r = subprocess.run([sys.executable, "-c", _SCRIPT, str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 3, r.stderr
    assert r.stdout == "x" * 200_000  # all of it, and nothing after exit_now
    assert r.stderr == "to stderr"
    assert (tmp_path / "thread.txt").read_text() == "finished"  # joined, not killed
    assert (tmp_path / "atexit.txt").read_text() == "ran"


def test_the_module_entry_exits_with_the_commands_status(tmp_path):
    ok = subprocess.run([sys.executable, "-m", "experiments.cli", "--version"], cwd=ROOT,
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and ok.stdout.startswith("hipsim ")
    bad = subprocess.run([sys.executable, "-m", "experiments.cli", "export",
                          str(tmp_path / "missing.json"), "--format", "json"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2, (bad.stdout, bad.stderr)
    assert "missing.json" in bad.stderr and "error" in bad.stderr
