"""The README's CLI tour (section "The CLI") runs as written.

Every line of the tour's ``bash`` block must parse with the real parser (the options it
shows exist, with the values it gives), and one slow test runs every line, in order, in one
folder and one process, as the README writes it, on a small log: ``--cycles 20`` becomes
``--cycles 3`` (the only change to any line). What the tour takes from outside hipsim is
made first, as a lab would have it: the checkout's ``experiments/configs`` (the pipeline
line names it), a LabVIEW TDMS recording ``rig/walk.tdms`` with its channel map (written
with nptdms from the tour's own ``data20`` log, in degrees, N mm and kN) and ``blocks/``,
four one-cycle block logs of a simulated wear test for ``track``. The sweep line is the
tour's trial run (``--max-points 2``) on a real local Ray cluster.
"""

import contextlib
import io
import json
import math
import os
import re
import shlex
from pathlib import Path

import numpy as np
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


def _write_labview_tdms(log, folder: Path) -> None:
    """``folder/walk.tdms`` and ``folder/map.json``: ``log`` as a LabVIEW VI would record it.

    Waveform channels (``wf_increment``, ``wf_start_time``) in the units a rig's VI uses:
    screw angles in degrees, torques in N mm, load in kN, AHRS and set points in degrees.
    """
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    folder.mkdir()
    deg = 180.0 / math.pi
    wf = {"wf_increment": 1.0 / log.sample_rate, "wf_start_offset": 0.0,
          "wf_start_time": np.datetime64("2026-12-01T09:30:00")}
    chans, ch = [], {}
    for i in range(3):
        chans += [ChannelObject("Data", f"Motor{i + 1}_Angle", log.theta[:, i] * deg, wf),
                  ChannelObject("Data", f"Motor{i + 1}_Torque", log.tau[:, i] * 1e3, wf)]
        ch[f"theta{i + 1}_rad"] = {"channel": f"Motor{i + 1}_Angle", "unit": "deg"}
        ch[f"tau{i + 1}_Nm"] = {"channel": f"Motor{i + 1}_Torque", "scale": 0.001}
    chans.append(ChannelObject("Data", "Load", log.load / 1e3, wf))
    ch["load_N"] = {"channel": "Load", "unit": "kN"}
    for j in range(2):
        for k, a in enumerate(("fe", "aa", "ier")):
            chans.append(ChannelObject("Data", f"AHRS{j + 1}_{a}",
                                       log.attitude[:, j, k] * deg, wf))
            ch[f"{a}{j + 1}_rad"] = {"channel": f"AHRS{j + 1}_{a}", "unit": "deg"}
    for k, a in enumerate(("fe", "aa", "ier")):
        chans.append(ChannelObject("Data", f"Ref_{a}", log.ref_q[:, k] * deg, wf))
        ch[f"ref_{a}_rad"] = {"channel": f"Ref_{a}", "unit": "deg"}
    chans.append(ChannelObject("Data", "Ref_Load", log.ref_load, wf))
    ch["ref_load_N"] = {"channel": "Ref_Load"}
    with TdmsWriter(folder / "walk.tdms") as w:
        w.write_segment([RootObject({"operator": "tour"}), GroupObject("Data"), *chans])
    (folder / "map.json").write_text(json.dumps({
        "schema": "hipsim.tdms-map/1", "group": "Data", "channels": ch,
        "profile": {"name": "iso14242-walking", "period_s": 1.0},
        "torque_timing": "period", "load_timing": "instant", "notes": "tour"}))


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


@pytest.fixture(scope="module")
def tour(tmp_path_factory):
    """Every tour line run in order in one folder: {line index: (exit status, stdout, err)}.

    One process: the commands share their compiled programs, as a user's session would not
    (each ``hipsim`` call is a process), but what each writes is the same.
    """
    pytest.importorskip("ray")
    from ident.logs.runlog import read_log

    cwd = tmp_path_factory.mktemp("tour")
    (cwd / "experiments").mkdir()
    (cwd / "experiments" / "configs").symlink_to(ROOT / "experiments" / "configs")
    here = os.getcwd()
    os.chdir(cwd)
    done = {}
    try:
        for i, argv in enumerate(RUN):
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
    return cwd, done


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # ray.init forks its helpers
@pytest.mark.parametrize("i", range(len(RUN)), ids=[" ".join(a) for a in RUN])
def test_the_tour_line_runs_as_written(tour, i):
    cwd, done = tour
    rc, out, err = done[i]
    assert rc == 0, (RUN[i], err[-3000:])
    _check(_small(RUN[i]), cwd, out)
