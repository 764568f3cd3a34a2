"""Result parts, resume, retries and the output-folder checks, with a pure-Python task.

The task here is a stand-in (no JAX) so that the bookkeeping is tested in milliseconds; the
real task function and Ray are tested in test_sweep_executors.py.
"""

import socket

import pyarrow.parquet as pq
import pytest

from experiments.cli.app import main
from experiments.sweep.executors import check_address
from experiments.sweep.runner import run_sweep
from experiments.sweep.spec import parse_spec
from experiments.sweep.store import ResultStore, read_results

TEXT = """
name = "store"
stages = ["generate", "identify"]
[grid]
seed = { range = [0, 5] }
torque_noise = [0.01, 0.02]
[generate]
source = "exact"
[run]
batch = 3
"""
QUIET = {"say": lambda s: None, "report": False, "compile_cache": None}


def fake_task(calls):
    def task(settings, points, cache, index):
        calls.append(index)
        return [{"point": p["index"], "point_key": p["key"], "status": "ok", "error": "",
                 "seed": p["axes"]["seed"],
                 "value": p["axes"]["seed"] * 1000 + p["axes"]["torque_noise"]}
                for p in points]
    return task


def _rows(table):
    return list(zip(table.column("point").to_pylist(), table.column("value").to_pylist(),
                    strict=True))


def test_resume_skips_finished_points_and_never_duplicates(tmp_path):
    spec = parse_spec(TEXT)
    calls = []
    first = run_sweep(spec, tmp_path / "o", task_fn=fake_task(calls), **QUIET)
    assert first.n_points == 10 and first.n_run == 10 and len(calls) == 4  # 3+2 per level
    ref = _rows(first.table)
    assert [p for p, _ in ref] == list(range(10))
    parts = sorted((tmp_path / "o" / "parts").glob("*.parquet"))
    kept = {p.name: p.read_bytes() for p in parts}
    # as if killed after 7 points: points 7, 8, 9 (the second task of level 2 and one of
    # the first) are missing
    for p in parts[7:]:
        p.unlink()
        del kept[p.name]
    calls.clear()
    again = run_sweep(spec, tmp_path / "o", task_fn=fake_task(calls), **QUIET)
    assert again.mode == "resume" and again.n_skipped == 7 and again.n_run == 3
    assert calls == [2, 3]  # only the tasks holding missing points run
    assert _rows(again.table) == ref
    for name, data in kept.items():  # finished parts untouched
        assert (tmp_path / "o" / "parts" / name).read_bytes() == data
    calls.clear()
    third = run_sweep(spec, tmp_path / "o", task_fn=fake_task(calls), **QUIET)
    assert calls == [] and third.n_run == 0 and _rows(third.table) == ref
    assert _rows(pq.read_table(tmp_path / "o" / "results.parquet")) == ref
    assert _rows(read_results(tmp_path / "o")) == ref


def test_max_points_runs_a_slice_and_the_next_run_resumes(tmp_path):
    spec = parse_spec(TEXT)
    full = run_sweep(spec, tmp_path / "ref", task_fn=fake_task([]), **QUIET)
    calls, lines = [], []
    quiet = {**QUIET, "say": lines.append}
    first = run_sweep(spec, tmp_path / "o", task_fn=fake_task(calls), max_points=4, **quiet)
    # tasks hold 3+2 points per noise level: 4 points take the first two tasks whole (5)
    assert calls == [0, 1] and first.n_run == 5 and first.n_left == 5
    assert "5 of the 10 pending to run now (--max-points 4" in lines[0]
    assert "5 left (run again to resume)" in lines[-1]
    part = run_sweep(spec, tmp_path / "o", task_fn=fake_task(calls), max_points=1,
                     **{**QUIET, "report": True})
    assert "**partial**: 8 of the spec's 10 points" in (tmp_path / "o" / "summary.md").read_text()
    calls.clear()
    assert part.n_left == 2
    rest = run_sweep(spec, tmp_path / "o", task_fn=fake_task(calls), max_points=100,
                     **{**QUIET, "report": True})
    assert calls == [3] and rest.n_left == 0 and _rows(rest.table) == _rows(full.table)
    assert "partial" not in (tmp_path / "o" / "summary.md").read_text()


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_max_points_must_be_a_positive_integer(tmp_path, bad):
    with pytest.raises(ValueError, match="--max-points: expected an integer >= 1"):
        run_sweep(parse_spec(TEXT), tmp_path / "o", task_fn=fake_task([]), max_points=bad,
                  **QUIET)
    assert not (tmp_path / "o").exists()  # refused before the folder is made


def test_a_failing_task_is_retried_once_then_recorded(tmp_path):
    spec = parse_spec(TEXT)
    attempts = {}

    def flaky(settings, points, cache, index):
        attempts[index] = attempts.get(index, 0) + 1
        if index == 1 and attempts[index] == 1:
            raise RuntimeError("transient")
        if index == 2:
            raise RuntimeError("always broken")
        return fake_task([])(settings, points, cache, index)

    res = run_sweep(spec, tmp_path / "o", task_fn=flaky, **QUIET)
    assert attempts == {0: 1, 1: 2, 2: 2, 3: 1}
    st = res.table.column("status").to_pylist()
    err = res.table.column("error").to_pylist()
    assert res.n_error == 3 and st[5:8] == ["error"] * 3 and st.count("ok") == 7
    assert all("always broken" in e for e in err[5:8])
    assert res.table.column("attempts").to_pylist()[5:8] == [2, 2, 2]
    # recorded errors count as done; --retry-failed runs them again
    attempts.clear()
    run_sweep(spec, tmp_path / "o", task_fn=flaky, **QUIET)
    assert attempts == {}
    ok = run_sweep(spec, tmp_path / "o", task_fn=fake_task([]), retry_failed=True, **QUIET)
    assert ok.n_run == 3 and ok.n_error == 0 and ok.table.num_rows == 10


def test_another_specs_folder_is_refused_unless_force(tmp_path):
    run_sweep(parse_spec(TEXT), tmp_path / "o", task_fn=fake_task([]), **QUIET)
    other = parse_spec(TEXT.replace("0.02]", "0.03]"))
    with pytest.raises(FileExistsError, match="another spec.*--force"):
        run_sweep(other, tmp_path / "o", task_fn=fake_task([]), **QUIET)
    res = run_sweep(other, tmp_path / "o", task_fn=fake_task([]), force=True, **QUIET)
    assert res.mode == "replace" and res.n_run == 10
    assert 0.03 in {round(v % 1000, 6) for v in res.table.column("value").to_pylist()}
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "mine.txt").write_text("keep")
    with pytest.raises(FileExistsError, match="not a sweep folder"):
        run_sweep(other, tmp_path / "x", task_fn=fake_task([]), force=True, **QUIET)
    assert (tmp_path / "x" / "mine.txt").read_text() == "keep"


def test_one_writer_per_folder(tmp_path):
    spec = parse_spec(TEXT)
    a = ResultStore(tmp_path / "o", spec)
    a.open("new", TEXT, 10)
    try:
        with pytest.raises(FileExistsError, match="another sweep"):
            ResultStore(tmp_path / "o", spec).open("resume", TEXT, 10)
    finally:
        a.close()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # nothing listens once the socket is closed


def test_a_ray_address_that_does_not_answer(tmp_path):
    port = _closed_port()
    for addr in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(ValueError, match="does not answer"):
            check_address(addr)
    with pytest.raises(ValueError, match="HOST:PORT"):
        check_address("nohost")
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(TEXT)
    with pytest.raises(ValueError, match="does not answer"):
        run_sweep(spec_file, tmp_path / "o", executor="ray", address=f"127.0.0.1:{port}",
                  task_fn=fake_task([]), **QUIET)
    assert not (tmp_path / "o").exists()  # refused before anything was written


def test_cli_bad_input_exits_2_before_any_task(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TEXT.replace("[grid]", "[grid]\nspeed = [1]"))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "hipsim sweep: error:" in err and "unknown axis 'speed'" in err
    good = tmp_path / "good.toml"
    good.write_text(TEXT)
    assert main(["sweep", str(good), "--out", str(tmp_path / "o"), "--address", "x:1"]) == 2
    assert "only with --executor ray" in capsys.readouterr().err
    assert main(["sweep", "builtin:nope", "--out", str(tmp_path / "o")]) == 2
    assert "built-in specs are" in capsys.readouterr().err
    assert main(["sweep", str(good), "--out", str(tmp_path / "o"), "--max-points", "0"]) == 2
    assert "--max-points: expected an integer >= 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
