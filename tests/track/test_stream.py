"""hipsim track's streaming on simulated block logs: resume, bad blocks, the CLI (slow tier).

One simulated wear test (4 blocks of 1 cycle, mu_h +30 % at 1.5 s, default sensors) serves
every test of the module. The last cycle stays open (its final samples are the smoother's
end transient), so 3 complete cycle rows and one provisional row (cycle 3, ``complete`` 0)
come out.
"""

import json
import shutil

import numpy as np
import pytest

from ident.logs.runlog import RunLog, read_log, write_log
from ident.track.stream import BlockError, read_cycles, track_logs

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def rig():
    from ctrl.rig.drift import DriftConfig
    from ctrl.rig.plant import static_params
    from ctrl.rig.true_rig import default_plant_config

    plant = default_plant_config()
    return plant.replace(drift=DriftConfig(mu_step=0.3, mu_step_time=1.5)), static_params(plant)


@pytest.fixture(scope="module")
def blocks(rig, tmp_path_factory):
    import ident
    from ctrl.rig.sensors import SensorConfig
    from experiments.studies.tracking import simulate_blocks

    plant, _ = rig
    d = tmp_path_factory.mktemp("blocks")
    for b, log in enumerate(simulate_blocks(plant, SensorConfig.default(),
                                            ident.iso14242_walking(), 4, 1, 0)):
        write_log(log, d / f"block{b:03d}.csv")
    return d


@pytest.fixture(scope="module")
def whole(rig, blocks, tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "run"
    s = track_logs([blocks], out, rig[1], plots=False)
    return out, s


def test_the_drift_is_recorded_and_the_run_tracks_it(rig, blocks, whole):
    side = json.loads((blocks / "block002.json").read_text())
    assert side["extra"]["plant"]["drift"]["mu_step"] == 0.3
    assert side["extra"]["block"]["start_s"] == 2.0
    out, s = whole
    assert s["finished"] and s["blocks_skipped"] == []
    t = read_cycles(out / "cycles.csv")
    assert list(t["cycle"]) == [0, 1, 2, 3]
    assert list(t["complete"]) == [True, True, True, False]
    assert s["open_rows"] == 1 and s["rows"] == 4
    # the open cycle's provisional row holds the samples seen: a whole cycle less the
    # smoother's end trim (4 / 120 s) and the window it has not finished
    assert 800 < t["n_rows"][3] < t["n_rows"][2]
    mu0 = float(rig[1].hip_mu)
    # cycle 0 before the step, 2 after it (cycle 1 holds it): each per-cycle estimate within
    # 5 of its stated std plus 2 % (the 1 % torque gain errors of the default sensors bias
    # c_F; mu_h is c_F less the thrust share, which amplifies that)
    for k, f in ((0, 1.0), (2, 1.3)):
        assert abs(t["mu_h"][k] / (f * mu0) - 1) < 5 * t["mu_h_std"][k] / mu0 + 0.02, k
    assert t["alarm"][1] and not t["alarm"][0]
    assert (out / "cycles.parquet").is_file()


def test_an_interrupted_run_resumes_without_duplicate_rows(rig, blocks, whole, tmp_path):
    out = tmp_path / "run"
    s = track_logs([blocks], out, rig[1], plots=False, stop_after=2)
    assert not s["finished"] and s["blocks_done"] == 2
    with open(out / "cycles.csv", "ab") as f:  # a crash after appending, before committing
        f.write(b"99,half a row")
    s = track_logs([blocks], out, rig[1], plots=False)
    assert s["resumed"] and s["finished"]
    assert (out / "cycles.csv").read_bytes() == (whole[0] / "cycles.csv").read_bytes()


@pytest.mark.parametrize("crash_after_block", [1, 3])
def test_a_crash_after_the_rows_before_the_state_loses_and_duplicates_nothing(
        rig, blocks, whole, tmp_path, monkeypatch, crash_after_block):
    """The process dies after a block's rows are appended and synced but before the state
    that commits them is written (block 1: a cycle straddles into the next block; block 3:
    the last one, whose completed cycles and open cycle must come out on the resume)."""
    from ident.track import stream

    out, real, n = tmp_path / "run", stream.atomic_write_text, {"state": 0}

    def dies_at_the_commit(path, text, **kw):
        if path.name == "state.json":
            n["state"] += 1
            if n["state"] == crash_after_block + 1:
                raise KeyboardInterrupt("killed before the commit")
        return real(path, text, **kw)

    monkeypatch.setattr(stream, "atomic_write_text", dies_at_the_commit)
    with pytest.raises(KeyboardInterrupt):
        track_logs([blocks], out, rig[1], plots=False)
    assert len(read_cycles(out / "cycles.csv")["cycle"]) >= crash_after_block  # rows written
    monkeypatch.setattr(stream, "atomic_write_text", real)
    s = track_logs([blocks], out, rig[1], plots=False)
    assert s["resumed"] and s["finished"]
    assert (out / "cycles.csv").read_bytes() == (whole[0] / "cycles.csv").read_bytes()


def test_more_blocks_replace_the_provisional_row_with_the_complete_one(rig, blocks, whole,
                                                                      tmp_path):
    d = tmp_path / "blocks"
    d.mkdir()
    for b in range(3):
        for ext in ("csv", "json"):
            shutil.copy(blocks / f"block{b:03d}.{ext}", d)
    out = tmp_path / "run"
    s = track_logs([d], out, rig[1], plots=False)
    t = read_cycles(out / "cycles.csv")
    assert s["finished"] and list(t["cycle"]) == [0, 1, 2] and not t["complete"][2]
    for ext in ("csv", "json"):  # the test goes on: its next block arrives
        shutil.copy(blocks / f"block003.{ext}", d)
    s = track_logs([d], out, rig[1], plots=False)
    assert s["resumed"] and s["blocks_done"] == 4
    assert (out / "cycles.csv").read_bytes() == (whole[0] / "cycles.csv").read_bytes()


def test_a_corrupt_block_is_skipped_and_the_good_ones_kept(rig, blocks, whole, tmp_path):
    d = tmp_path / "blocks"
    shutil.copytree(blocks, d)
    text = (d / "block001.csv").read_text().splitlines()
    (d / "block001.csv").write_text("\n".join(text[:500] + ["1,2,not a number"] + text[501:]))
    msgs = []
    s = track_logs([d], tmp_path / "run", rig[1], plots=False, warn=msgs.append)
    assert [p.endswith("block001.csv") for p, _ in s["blocks_skipped"]] == [True]
    assert len(msgs) == 1 and "block001.csv" in msgs[0] and "skipped" in msgs[0]
    t = read_cycles(tmp_path / "run" / "cycles.csv")
    # cycle 1 is lost with its block; cycle 0 closes at the gap (without the samples the
    # smoother's overlap with block 1 would have given), cycle 2 follows the gap, cycle 3
    # stays open (provisional)
    assert list(t["cycle"]) == [0, 2, 3] and list(t["complete"]) == [True, True, False]
    ref = read_cycles(whole[0] / "cycles.csv")
    assert t["n_rows"][0] < ref["n_rows"][0]
    for k in (0, 1):  # the same estimates within 3 std (cycle 0 is nearly the same data)
        assert abs(t["mu_h"][k] - ref["mu_h"][2 * k]) < 3 * ref["mu_h_std"][2 * k]


def _shifted(log: RunLog, **extra) -> RunLog:
    meta = json.loads(json.dumps(log.meta))
    for k, v in extra.items():
        if k == "start_s":
            meta["extra"]["block"]["start_s"] = v
        elif k == "profile":
            meta["profile"]["name"] = v
    return RunLog(t=log.t, theta=log.theta, tau=log.tau, load=log.load, attitude=log.attitude,
                  ref_q=log.ref_q, ref_load=log.ref_load, meta=meta)


@pytest.mark.parametrize("change, match", [
    ({"start_s": 1.5}, "gap of 0.5 s"), ({"start_s": 0.5}, "overlap"),
    ({"profile": "other-walk"}, "profile 'other-walk'")])
def test_a_block_that_does_not_continue_is_an_error(rig, blocks, tmp_path, change, match):
    d = tmp_path / "blocks"
    d.mkdir()
    shutil.copy(blocks / "block000.csv", d)
    shutil.copy(blocks / "block000.json", d)
    write_log(_shifted(read_log(blocks / "block001.csv"), **change), d / "block001.csv")
    with pytest.raises(BlockError, match=match) as e:
        track_logs([d], tmp_path / "run", rig[1], plots=False)
    assert "block000.csv" in str(e.value) and "block001.csv" in str(e.value)
    # what was done stays committed: the first block is in the state (its cycle still open:
    # its last samples wait for the next block's overlap), so a corrected run resumes there
    state = json.loads((tmp_path / "run" / "state.json").read_text())
    assert [b["path"].endswith("block000.csv") for b in state["blocks"]] == [True]


def test_another_sample_rate_is_an_error(rig, blocks, tmp_path):
    d = tmp_path / "blocks"
    d.mkdir()
    shutil.copy(blocks / "block000.csv", d)
    shutil.copy(blocks / "block000.json", d)
    log = read_log(blocks / "block001.csv")
    meta = json.loads(json.dumps(log.meta))
    meta["sample_rate_hz"] = 500.0
    sub = slice(None, None, 2)
    write_log(RunLog(t=np.arange(len(log.t[sub])) / 500.0, theta=log.theta[sub],
                     tau=log.tau[sub], load=log.load[sub], attitude=log.attitude[sub],
                     ref_q=log.ref_q[sub], ref_load=log.ref_load[sub],
                     meta={**meta, "n_samples": len(log.t[sub])}), d / "block001.csv")
    with pytest.raises(BlockError, match="sample rate 500 Hz"):
        track_logs([d], tmp_path / "run", rig[1], plots=False)


def test_the_cli(blocks, tmp_path, capsys):
    from experiments.cli.app import main

    out = tmp_path / "trk"
    assert main(["track", str(blocks), "--out", str(out), "--no-progress"]) == 0
    said = capsys.readouterr().out
    assert "4 block(s) done" in said and "provisional" in said
    # --torque-gain auto: the collection PD in the sidecar is replayed against the torques;
    # its gains are the sensors' (1 + 1 % std per motor), recovered to well under 0.1 %
    assert "from the collection PD's replay of" in said
    marker = json.loads((out / "track.json").read_text())
    gains = np.asarray(marker["settings"]["torque_gain"])
    assert "replay" in marker["torque_gain_source"]
    side = json.loads((blocks / "block000.json").read_text())
    assert side["extra"]["sensors"]["torque_gain_error"] == 0.01
    assert np.all(np.abs(gains - 1) < 0.05) and np.any(np.abs(gains - 1) > 1e-3)
    assert {p.name for p in (out / "plots").iterdir()} == {"specimen_friction.png",
                                                         "screw_friction.png"}
    assert main(["track", str(blocks), "--out", str(out), "--no-progress"]) == 0  # resume
    assert "resumed" in capsys.readouterr().out
    # other gains than the run's: refused, the run kept
    assert main(["track", str(blocks), "--out", str(out), "--no-progress",
                 "--torque-gain", "1,1,1"]) == 2
    assert "other settings" in capsys.readouterr().err
    for bad, match in (("1,2", "three comma-separated"), ("1,1,9", "in [0.5, 2]"),
                       (str(tmp_path / "nope.json"), "cannot read it as JSON")):
        assert main(["track", str(blocks), "--out", str(tmp_path / "g"), "--no-progress",
                     "--torque-gain", bad]) == 2
        assert match in capsys.readouterr().err, bad
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("not a track run")
    assert main(["track", str(blocks), "--out", str(other), "--no-progress"]) == 2
    assert "not a hipsim track run" in capsys.readouterr().err
