"""The CLI starts light: the parser imports no JAX, --version, -q, progress rules, TOML config.

issue 20: ``hipsim --help`` and every ``hipsim CMD --help`` under 1 s, which needs a parser
that imports neither JAX nor the commands' heavy dependencies (timed by
``benchmarks/bench_startup.py``; here the structure that makes it fast is checked).
"""

import importlib.metadata
import io
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.cli import app

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("jax", "jaxlib", "numpy", "scipy", "matplotlib", "ident", "ctrl", "optax", "equinox",
         "tqdm", "yaml", "pyarrow")


def test_building_the_parser_imports_nothing_heavy():
    code = ("import sys\nfrom experiments.cli.app import build_parser\nbuild_parser()\n"
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       check=True)
    assert r.stdout.strip() == "", f"build_parser() imported: {r.stdout.strip()}"


def test_help_of_the_cli_and_every_command(capsys):
    names = app.command_names()
    assert {"repro", "generate", "compare", "identify", "export", "pipeline"} <= set(names)
    for argv in [["--help"]] + [[n, "--help"] for n in names]:
        with pytest.raises(SystemExit) as e:
            app.build_parser().parse_args(argv)
        assert e.value.code == 0, argv
        out = capsys.readouterr().out
        assert out.startswith("usage: hipsim"), argv
        assert "--quiet" in out, argv  # -q is accepted before and after the command


def test_version_matches_the_installed_package(capsys):
    import experiments

    want = importlib.metadata.version("hipsim")
    assert experiments.__version__ == want
    with pytest.raises(SystemExit) as e:
        app.build_parser().parse_args(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"hipsim {want}"


class _Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self._tty = tty

    def isatty(self):
        return self._tty


@pytest.mark.parametrize("argv, tty, progress, silenced", [
    (["identify", "x.csv", "--out", "r"], True, True, False),
    (["identify", "x.csv", "--out", "r"], False, False, False),  # redirected stderr: no bar
    (["-q", "identify", "x.csv", "--out", "r"], True, False, True),
    (["identify", "x.csv", "--out", "r", "--quiet"], True, False, True),
    (["-q", "export", "run", "--format", "json", "--out", "-"], True, None, False),  # data
    (["-q", "pipeline", "--print-config"], True, False, False),
])
def test_quiet_and_the_terminal_rule(monkeypatch, argv, tty, progress, silenced):
    monkeypatch.setattr(sys, "stderr", _Stream(tty))
    args = app.build_parser().parse_args(argv)
    assert app._output_options(args) is silenced
    if progress is not None:
        assert args.no_progress is (not progress)


def test_print_config_is_toml_that_config_reads_back(tmp_path, capsys):
    from experiments.cli.config import load_config

    assert app.main(["pipeline", "--print-config"]) == 0
    text = capsys.readouterr().out
    f = tmp_path / "printed.toml"
    f.write_text(text)
    assert load_config(f) == load_config(None)
    # and a changed value survives the round trip through the printer
    f.write_text(text.replace("cycles = 20", "cycles = 7"))
    cfg = load_config(f)
    assert cfg.generate.cycles == 7
    capsys.readouterr()
    assert app.main(["pipeline", "--config", str(f), "--print-config"]) == 0
    g = tmp_path / "again.toml"
    g.write_text(capsys.readouterr().out)
    assert load_config(g) == cfg


def test_the_quiet_option_is_not_reset_by_the_subparser():
    args = app.build_parser().parse_args(["-q", "repro"])
    assert args.quiet is True
    args = app.build_parser().parse_args(["repro"])
    assert args.quiet is False
