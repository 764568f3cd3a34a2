"""The CLI's top-level guard: bad input is one line and exit 2, a bug is a short message with
the traceback in a file (exit 3), never a raw traceback; unwritable outputs fail first."""

from __future__ import annotations

import argparse

import pytest

from experiments.cli import main
from experiments.cli.app import EXIT_INTERNAL, _guarded
from ident.logs.validate import LogFormatError


def _args(exc):
    def run(_args):
        raise exc

    return argparse.Namespace(command="demo", _run=run)


def test_a_bug_is_a_short_message_and_a_traceback_file(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HIPSIM_CRASH_DIR", str(tmp_path))
    assert _guarded(_args(RuntimeError("boom\nsecond line")), False) == EXIT_INTERNAL
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "internal error: RuntimeError: boom second line" in err
    (log,) = tmp_path.glob("hipsim-crash-demo-*.log")
    assert str(log) in err and "Traceback (most recent call last)" in log.read_text()


@pytest.mark.parametrize("exc, words", [
    (LogFormatError("run.csv", "bad", kind="nan", column="tau1_Nm", sample=3),
     "run.csv, column 'tau1_Nm', sample 3: bad"),
    (PermissionError(13, "Permission denied", "/ro/out"), "Permission denied: '/ro/out'"),
    (IsADirectoryError(21, "Is a directory", "/x/params.json"), "/x/params.json"),
    (FileExistsError("out exists"), "out exists"),
])
def test_input_errors_are_one_line_and_exit_2(exc, words, capsys):
    assert _guarded(_args(exc), False) == 2
    err = capsys.readouterr().err
    assert err.startswith("hipsim demo: error: ") and words in err and err.count("\n") == 1


@pytest.mark.parametrize("argv, words", [
    (["generate", "--cycles", "1", "--out", "/sys/hipsim-out"], "--out /sys/hipsim-out"),
    (["generate", "--seed", str(10**30), "--out", "{tmp}/g"], "--seed"),
    (["identify", "datasets/synthetic/iso14242-walking-seed0", "--out", "/sys/hipsim-id"],
     "not writable"),
    (["compare", "--params", "{tmp}/params.json", "--out", "/sys/hipsim-cmp"], "not writable"),
    (["identify", "datasets/synthetic/iso14242-walking-seed0", "--method", "wls", "--method",
      "wls", "--out", "{tmp}/i"], "more than once"),
    (["identify", "datasets/synthetic/iso14242-walking-seed0", "--torque-calibration-std",
      "5", "--out", "{tmp}/i"], "torque_calibration_std"),
])
def test_commands_refuse_bad_options_and_outputs_before_working(argv, words, tmp_path,
                                                                capsys):
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if "error:" in ln]
    assert len(err) == 1 and words in err[0], err
