"""The README's CLI tour (section "The CLI") runs as written.

Every line of the tour's ``bash`` block must parse with the real parser (the options it
shows exist, with the values it gives), and the commands that fit the test budget run end
to end on a small log: ``--help``, ``repro`` (text, ``--json``, ``--plot``), ``generate``
(3 cycles instead of 20: the "small log"), ``identify --model smooth`` of that log and
``export`` of the run as the README writes them. The output-error ``identify``, ``compare``,
the LuGre lines and ``pipeline`` are each run on small inputs by their own slow tests
(tests/cli/test_identify_reversals_cli.py, tests/control/test_compare.py,
tests/cli/test_pipeline.py); here they are parsed only.
"""

import json
import re
import shlex
from pathlib import Path

import pytest

from experiments.cli import app

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _tour() -> list[list[str]]:
    m = re.search(r"### The CLI\n+```bash\n(?P<block>.*?)```", README, re.S)
    assert m, "README: no '### The CLI' section with a bash block"
    lines = []
    for ln in m["block"].splitlines():
        ln = ln.split("#")[0].strip()
        if ln:
            argv = shlex.split(ln)
            assert argv[0] == "hipsim", ln
            lines.append(argv[1:])
    return lines


TOUR = _tour()


def test_the_tour_covers_every_command():
    used = {a[0] for a in TOUR if a and not a[0].startswith("-")}
    assert {"repro", "generate", "identify", "export", "compare", "pipeline"} <= used


@pytest.mark.parametrize("argv", TOUR, ids=[" ".join(a) for a in TOUR])
def test_every_tour_line_parses(argv, capsys):
    parser = app.build_parser()
    if argv == ["--help"]:
        with pytest.raises(SystemExit) as e:
            parser.parse_args(argv)
        assert e.value.code == 0
        return
    args = parser.parse_args(argv)  # an unknown option or a bad value exits 2 here
    assert args.command == argv[0]


def _small(argv: list[str]) -> list[str]:
    """The tour line on a small log: 20 cycles become 3 (the only change)."""
    out = list(argv)
    if "--cycles" in out:
        out[out.index("--cycles") + 1] = "3"
    return out


@pytest.mark.slow
def test_the_cheap_tour_commands_run_as_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    ran = []
    for argv in TOUR:
        if argv[0] == "repro":
            assert app.main(argv) == 0, argv
            out = capsys.readouterr().out
            if "--json" in argv:
                assert "paper" in json.loads(out)  # only JSON on stdout
            ran.append(argv)
    assert (tmp_path / "out" / "repro_torque_parts.png").is_file()
    gen = next(a for a in TOUR if a[0] == "generate" and "lugre" not in a)
    assert app.main(_small(gen)) == 0
    data = gen[gen.index("--out") + 1]
    smooth = next(a for a in TOUR if a[0] == "identify" and "smooth" in a)
    assert smooth[1] == data  # the tour identifies the log it generated
    rc = app.main(smooth)
    err = capsys.readouterr().err
    assert rc == 0, err
    run = smooth[smooth.index("--out") + 1]
    report = (tmp_path / run / "report.md").read_text()
    assert report.startswith("# hipsim identify\n\n- **Identified**")
    export = next(a for a in TOUR if a[0] == "export")
    export = [run if x == export[1] else x for x in export]  # the smooth run's folder
    assert app.main(export) == 0, capsys.readouterr().err
    fmt = export[export.index("--format") + 1]
    assert (tmp_path / run / f"export.{fmt}").is_file()
    ran += [gen, smooth, export]
    assert len(ran) >= 6
