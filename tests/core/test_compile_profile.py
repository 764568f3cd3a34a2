"""ident.core.compile_profile: JAX's compile events, attributed to stages."""

import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

from ident.core import compile_profile as cp

ROOT = Path(__file__).resolve().parents[2]


def test_summarise_attributes_events_to_the_last_mark_and_sums_repeated_stages():
    ev = [{"event": "trace", "fun": "f", "start": 0.5, "duration": 0.1},
          {"event": "mark", "name": "a", "start": 1.0},
          {"event": "compile", "fun": "f", "start": 1.5, "duration": 0.2},
          {"event": "mark", "name": "b", "start": 2.0},
          {"event": "mark", "name": "a", "start": 3.0},
          # a cache load inside a compile event: a load, not an XLA compile
          {"event": "compile", "fun": "g", "start": 3.1, "duration": 0.2},
          {"event": "cache_load", "fun": "", "start": 3.2, "duration": 0.05}]
    s = cp.summarise(ev, t_end=4.0)
    assert list(s) == ["(before)", "a", "b"]
    assert s["(before)"]["trace"] == pytest.approx(0.1)
    assert s["a"]["n_compiled"] == 1 and s["a"]["compile"] == pytest.approx(0.2)
    assert s["a"]["n_loaded"] == 1 and s["a"]["cache_load"] == pytest.approx(0.2)
    assert s["a"]["wall"] == pytest.approx(2.0)  # 1..2 and 3..4
    assert s["b"]["wall"] == pytest.approx(1.0) and s["b"]["n_compiled"] == 0


def test_a_load_in_another_thread_during_a_long_compile_leaves_it_a_compile():
    ev = [{"event": "mark", "name": "a", "start": 0.0},
          {"event": "compile", "fun": "big", "start": 1.0, "duration": 2.0, "thread": "w"},
          {"event": "compile", "fun": "small", "start": 1.5, "duration": 0.01,
           "thread": "MainThread"},
          {"event": "cache_load", "fun": "", "start": 1.5, "duration": 0.01,
           "thread": "MainThread"}]
    s = cp.summarise(ev, t_end=4.0)["a"]
    assert s["n_compiled"] == 1 and s["compile"] == pytest.approx(2.0)
    assert s["n_loaded"] == 1 and s["cache_load"] == pytest.approx(0.01)


def test_no_before_row_without_events_before_the_first_mark():
    s = cp.summarise([{"event": "mark", "name": "x", "start": 0.0}], t_end=1.0)
    assert list(s) == ["x"]


def test_recording_in_process_sees_a_new_program(tmp_path):
    assert cp.install(str(tmp_path / "p.jsonl"))
    cp.mark("here")
    n0 = len(cp.events())

    @jax.jit
    def f(x):
        return jnp.sin(x) * 3.0 + 1.0

    f(jnp.arange(7.0)).block_until_ready()  # a shape no other test uses
    new = cp.events()[n0:]
    kinds = {e["event"] for e in new}
    assert {"trace", "lower", "compile"} <= kinds
    assert any(e["fun"].endswith("f") or "f" in e["fun"] for e in new if e["event"] == "trace")


@pytest.mark.slow
def test_the_cli_writes_the_profile_at_exit_with_identify_stages(tmp_path):
    """A command writes the profile when it exits; ``hipsim identify`` names each stage in
    it (bench_pipeline's stage table)."""
    import os

    prof = tmp_path / "prof.jsonl"
    env = {**os.environ, "HIPSIM_COMPILE_PROFILE": str(prof), "PYTHONPATH": str(ROOT)}
    log = ROOT / "datasets" / "synthetic" / "iso14242-walking-seed0"
    r = subprocess.run([sys.executable, "-m", "experiments.cli", "identify", str(log),
                        "--model", "smooth", "--no-validation-profile", "--cutoff-hz", "150",
                        "--out", str(tmp_path / "id"), "-q"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    ev = [json.loads(x) for x in prof.read_text().splitlines()]
    assert any(e["event"] == "compile" for e in ev)
    assert all(e["duration"] >= 0 for e in ev if "duration" in e)
    marks = [e["name"] for e in ev if e["event"] == "mark"]
    assert marks[0] == "reading log" and marks[-1] == "writing the report and figures"
    assert "fit wls" in marks
    s = cp.summarise(ev, t_end=prof.stat().st_mtime)
    assert all(s[m]["wall"] >= 0 for m in marks)
