"""The README's CLI tour (section "The CLI") runs as written.

Every line of the tour's ``bash`` block must parse with the real parser (the options it
shows exist, with the values it gives), and one slow test per line runs it as the README
writes it, on a small log: ``--cycles 20`` becomes ``--cycles 3`` and the design runs 2
random starts instead of 8 (the only changes to any line), and checks what it wrote. The
lines form independent chains: a line joins the chain of every line that writes or reads a
folder it names (``data20`` -> ``id20`` ->
``id20/params.json`` ...). Each chain runs in README order in a folder of its own, in one
process, and each is a test class, so that xdist (``--dist loadscope`` schedules a class
as a unit) spreads the chains over its workers; a line that needed another chain's output
would fail there, and ``test_the_chains_run_every_line_once`` checks that no line is left
out. What the tour takes from outside hipsim is made first, as a lab would have it: the
checkout's ``experiments/configs`` (the pipeline line names it), a LabVIEW TDMS recording
``rig/walk.tdms`` with its channel map (written with nptdms from the tour's own ``data20``
log, in degrees, N mm and kN, so ``rig`` is in the ``data20`` chain) and ``blocks/``, four
one-cycle block logs of a simulated wear test for ``track``. The sweep line is the tour's
trial run (``--max-points 2``) on a real local Ray cluster.
"""

import contextlib
import io
import json
import os
import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from inputlogs import tdms_mapping, write_tdms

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
    """The tour line made small: 20 cycles become 3, and the design runs 2 random starts
    instead of its default 8 (each start is a full optimisation; the files and checks are
    those of any number of starts). Nothing else changes."""
    out = list(argv)
    if "--cycles" in out:
        out[out.index("--cycles") + 1] = "3"
    if out[0] == "design-excitation" and "--starts" not in out:
        out += ["--starts", "2"]
    return out


def _write_labview_tdms(log, folder: Path) -> None:
    """``folder/walk.tdms`` and ``folder/map.json``: ``log`` as a LabVIEW VI would record it
    (waveform channels with their start time, in the units a rig's VI uses)."""
    folder.mkdir()
    start = np.datetime64("2026-12-01T09:30:00")
    write_tdms(folder / "walk.tdms", log, operator="tour",
               channel_props=lambda name: {"wf_start_time": start})
    (folder / "map.json").write_text(json.dumps(
        tdms_mapping(profile="iso14242-walking", period_s=1.0, notes="tour")))


def _write_blocks(folder: Path) -> None:
    import ident
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config
    from experiments.studies.tracking import simulate_blocks
    from ident.logs.runlog import write_log

    folder.mkdir()
    for b, log in enumerate(simulate_blocks(default_plant_config(), SensorConfig.default(),
                                            ident.iso14242_walking(), 4, 1, 0)):
        write_log(log, folder / f"block{b:03d}.csv")


def _check_design(o: Path) -> None:
    """The design's files (what test_design_slow checked on a small design, at full size)."""
    dj = json.loads((o / "design.json").read_text())
    assert dj["schema"] == "hipsim.design/1" and dj["n_feasible"] >= 1
    assert dj["check_grid"] == 10 * dj["n_grid"]  # checked on a 10x denser grid
    assert "What no trajectory can identify" in (o / "report.md").read_text()
    run = np.loadtxt(o / "run.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(run[0, 1:4], run[-1, 1:4], atol=1e-12)  # back to rest pose
    assert (o / "trajectory.png").is_file()


def _check_designed_run(cwd: Path, o: Path) -> None:
    """The rig ran the design: its reference is the designed trajectory, tracked closely."""
    import jax.numpy as jnp

    from ident.design.trajectory import FourierTrajectory, evaluate
    from ident.logs.runlog import read_log

    tr = json.loads((cwd / "exc" / "design.json").read_text())["trajectory"]
    traj = FourierTrajectory(a0=jnp.asarray(tr["a0_rad"]), a=jnp.asarray(tr["a_rad"]),
                             b=jnp.asarray(tr["b_rad"]), f0=jnp.asarray(tr["f0_n"]),
                             fa=jnp.asarray(tr["fa_n"]), fb=jnp.asarray(tr["fb_n"]),
                             period=tr["period_s"])
    assert json.loads((o / "config.json").read_text())["period_s"] == tr["period_s"] == 2.0
    log = read_log(o / "log.csv")
    q_ref = np.asarray(evaluate(traj, jnp.asarray(log.t))[0])
    # profile.csv loads back as the designed series (exact least squares on its samples) and
    # the log keeps the reference to its CSV precision (~1e-12 rad)
    np.testing.assert_allclose(log.ref_q, q_ref, atol=1e-9)
    # the collection PD tracks it within a fraction of a degree (20 Hz bandwidth, AHRS noise
    # 0.05 deg): 1 deg would mean the run did not follow the design
    assert np.max(np.abs(log.attitude[:, 0] - q_ref)) < np.radians(1.0)


def _check(argv: list[str], cwd: Path, out: str) -> None:
    """What each command must have written (beyond exit status 0)."""
    import pyarrow.parquet as pq

    from ident.logs.runlog import read_log

    cmd = argv[0]
    o = cwd / argv[argv.index("--out") + 1] if "--out" in argv else None
    if cmd == "repro" and "--json" in argv:
        assert "paper" in json.loads(out)  # only JSON on stdout
    elif cmd == "repro" and "--plot" in argv:
        assert (cwd / argv[argv.index("--plot") + 1] / "repro_torque_parts.png").is_file()
    elif cmd == "repro":
        assert "paper" in out
    elif cmd == "generate" and "exc/profile.csv" in argv:
        _check_designed_run(cwd, o)
    elif cmd in ("generate", "import-tdms"):
        log = read_log(o / "log.csv")
        assert log.n_samples > 0 and np.all(np.isfinite(log.tau))
    elif cmd == "identify":
        assert (o / "params.json").is_file()
        assert (o / "report.md").read_text().startswith("# hipsim identify\n\n- **Identified**")
    elif cmd == "export":
        fmt = argv[argv.index("--format") + 1]
        assert (cwd / argv[1] / f"export.{fmt}").is_file()
    elif cmd == "compare":
        folder = o if o is not None else cwd / Path(argv[argv.index("--params") + 1]).parent \
            / "compare"
        report = (folder / "report.md").read_text()
        assert report.startswith("# hipsim compare") and (folder / "comparison.json").is_file()
        if "--drift" in argv:
            assert "augmented-adaptive" in report
        if "lugre" in argv:
            assert "augmented-lugre" in report
    elif cmd == "pipeline":
        assert (o / "report.md").read_text().startswith("# hipsim pipeline report")
    elif cmd == "design-excitation":
        _check_design(o)
    elif cmd == "track":
        assert any(o.iterdir())
    elif cmd == "sweep":
        t = pq.read_table(o / "results.parquet")
        assert t.num_rows == 2 and set(t.column("status").to_pylist()) == {"ok"}
        assert "**partial**: 2 of the spec's 20 points" in (o / "summary.md").read_text()
    else:
        raise AssertionError(f"no check for the tour command {cmd!r}")


RUN = [a for a in TOUR if a != ["--help"]]  # --help: test_every_tour_line_parses runs it
MADE_FROM = {"rig": "data20"}  # what the tests write for a line, from which tour folder


def _chains(lines: list[list[str]]) -> list[tuple[set[str], list[int]]]:
    """The independent chains of ``lines``: (the folders they name, their line indices).

    A line names a folder by an ``--out`` value or by the first part of a path; lines that
    name a common folder are in one chain, and so are the lines that name none (they only
    print). An input the tests make joins the folder it is made from (``MADE_FROM``).
    """
    outs = {a[a.index("--out") + 1].rstrip("/") for a in lines if "--out" in a}
    chains: list[tuple[set[str], list[int]]] = []
    for i, argv in enumerate(lines):
        f = {t.split("/")[0] for t in argv[1:]
             if not t.startswith("-") and ("/" in t or t in outs)}
        f |= {MADE_FROM[n] for n in f if n in MADE_FROM}
        new = (f, [i])
        for c in [c for c in chains if (c[0] & f) or not (c[0] or f)]:
            chains.remove(c)
            new = (new[0] | c[0], sorted(new[1] + c[1]))
        chains.append(new)
    return chains


CHAINS = _chains(RUN)


def chain(*folders: str | None) -> list[int]:
    """The README-ordered lines of the chains naming ``folders`` (None: the printing one)."""
    found = [c for c in CHAINS if any(f in c[0] if f else not c[0] for f in folders)]
    assert len(found) == len(folders), f"no tour chain for each of {folders}"
    return sorted(i for c in found for i in c[1])


def _run_lines(cwd: Path, lines: list[int]) -> dict:
    """``lines`` run in order in ``cwd``: {line index: (exit status, stdout, stderr)}.

    One process: the commands share their compiled programs, as a user's session would not
    (each ``hipsim`` call is a process), but what each writes is the same.
    """
    from ident.logs.runlog import read_log

    (cwd / "experiments").mkdir()
    (cwd / "experiments" / "configs").symlink_to(ROOT / "experiments" / "configs")
    here = os.getcwd()
    os.chdir(cwd)
    done = {}
    try:
        for i in lines:
            argv = RUN[i]
            if argv[0] == "import-tdms":
                _write_labview_tdms(read_log(cwd / "data20" / "log.csv"), cwd / "rig")
            if argv[0] == "track":
                _write_blocks(cwd / "blocks")
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    rc = app.main(_small(argv))
                except SystemExit as e:  # argparse errors
                    rc = e.code
            done[i] = (rc, out.getvalue(), err.getvalue())
    finally:
        os.chdir(here)
    return done


def pytest_generate_tests(metafunc):
    if "line" in metafunc.fixturenames:  # a chain's lines, one test each
        lines = chain(*metafunc.cls.FOLDERS)
        metafunc.parametrize("line", lines, ids=[" ".join(RUN[i]) for i in lines])


class _Chain:
    """One chain of the tour, run in README order in a folder of its own (class fixture)."""

    FOLDERS: tuple[str | None, ...] = ()
    NEEDS: str | None = None  # a module the chain needs beyond hipsim's own

    @pytest.fixture(scope="class")
    def tour(self, tmp_path_factory):
        if self.NEEDS:
            pytest.importorskip(self.NEEDS)
        cwd = tmp_path_factory.mktemp("tour")
        return cwd, _run_lines(cwd, chain(*self.FOLDERS))

    @pytest.mark.slow
    def test_the_tour_line_runs_as_written(self, tour, line):
        cwd, done = tour
        rc, out, err = done[line]
        assert rc == 0, (RUN[line], err[-3000:])
        _check(_small(RUN[line]), cwd, out)


class TestRepro(_Chain):
    FOLDERS = (None, "out")


class TestData20(_Chain):
    """generate, identify (both models), export, compare (also --drift), import-tdms."""

    FOLDERS = ("data20",)


class TestLugre(_Chain):
    FOLDERS = ("lugre20",)


class TestPipeline(_Chain):
    FOLDERS = ("run",)


class TestDesignedExcitation(_Chain):
    FOLDERS = ("exc",)


class TestTrack(_Chain):
    FOLDERS = ("track01",)


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # ray.init forks its helpers
class TestSweep(_Chain):
    FOLDERS = ("sweep01",)
    NEEDS = "ray"


def test_the_chains_run_every_line_once():
    classes = [c for c in globals().values()
               if isinstance(c, type) and issubclass(c, _Chain) and c is not _Chain]
    assert sorted(i for c in classes for i in chain(*c.FOLDERS)) == list(range(len(RUN)))
    assert len(CHAINS) >= 7  # the tour is not one chain (the classes spread over workers)
