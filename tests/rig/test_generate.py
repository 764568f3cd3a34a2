"""``hipsim generate``: determinism, refusal to overwrite, the files it writes, the shipped run.

Every run here uses the default rig (one compiled program, shared with tests/rig/test_plant.py)
and one warm-up + one logged cycle, so each costs about a second after the first.
"""

import json
import re

import numpy as np
import pytest

from ctrl.rig.true_rig import default_true_params
from experiments.cli import main
from ident.logs.runlog import COLUMNS, read_log
from ident.model.data import dataset_dir
from ident.model.params_io import params_to_json_dict, save_params

FILES = ("log.csv", "log.json", "config.json")
SHIPPED = "synthetic/iso14242-walking-seed0"


def _gen(out, *extra, seed=0, cycles=1):
    return main(["generate", "--cycles", str(cycles), "--seed", str(seed), "--out", str(out),
                 "--no-progress", *extra])


@pytest.fixture(scope="module")
def run_a(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "a"
    assert _gen(out) == 0
    return out


@pytest.mark.slow
def test_same_seed_same_bytes(run_a, tmp_path):
    out = tmp_path / "b"
    assert _gen(out) == 0
    for name in FILES:
        assert (out / name).read_bytes() == (run_a / name).read_bytes(), name


@pytest.mark.slow
def test_different_seed_different_noise(run_a, tmp_path):
    out = tmp_path / "c"
    assert _gen(out, seed=1) == 0
    a, b = read_log(run_a / "log.csv"), read_log(out / "log.csv")
    assert a.meta["seed"] == 0 and b.meta["seed"] == 1
    # the reference is the same, the measurements are not
    np.testing.assert_array_equal(a.ref_q, b.ref_q)
    for field in ("tau", "load", "attitude"):
        assert not np.array_equal(getattr(a, field), getattr(b, field)), field


@pytest.mark.slow
def test_log_contents(run_a):
    log = read_log(run_a / "log.csv")
    assert log.n_samples == 1000 and log.cycles() == 1
    assert log.meta["source"] == "synthetic"
    assert log.meta["true_params"] == params_to_json_dict(default_true_params())
    assert log.meta["extra"]["plant"]["friction_law"] == "stribeck"
    cfg = json.loads((run_a / "config.json").read_text())
    assert cfg["schema"] == "hipsim.generate/1" and cfg["seed"] == 0 and cfg["cycles"] == 1
    # the warm-up was dropped: the log starts at t = 0 on phase 0 of the profile
    assert log.t[0] == 0.0
    # no temporary directories left beside the output
    assert sorted(p.name for p in run_a.parent.iterdir()) == ["a"]


@pytest.mark.slow
def test_refuses_existing_without_force(run_a, tmp_path, capsys):
    before = (run_a / "log.csv").read_bytes()
    assert _gen(run_a, seed=5) == 2
    assert "already exists" in capsys.readouterr().err
    assert (run_a / "log.csv").read_bytes() == before
    # a directory that is not a generate run is never replaced, even with --force
    other = tmp_path / "precious"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    assert _gen(other, "--force") == 2
    assert "refusing" in capsys.readouterr().err
    assert (other / "notes.txt").read_text() == "keep me"


@pytest.mark.slow
def test_force_replaces_a_run(tmp_path):
    out = tmp_path / "r"
    assert _gen(out, seed=2) == 0
    assert _gen(out, "--force", seed=3) == 0
    assert read_log(out / "log.csv").meta["seed"] == 3
    # the old run and the temporary directory are gone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


@pytest.mark.slow
def test_true_params_file_and_parquet(tmp_path):
    p = default_true_params().replace(slider_mass=3.3)
    f = save_params(p, tmp_path / "rig.json")
    out = tmp_path / "pq"
    assert _gen(out, "--true-params", str(f), "--format", "parquet") == 0
    log = read_log(out / "log.parquet")
    assert log.meta["true_params"]["fields"]["slider_mass"]["value"] == 3.3
    assert list(log.to_columns()) == list(COLUMNS)


@pytest.mark.parametrize("args, needle", [
    (["--cycles", "0"], "--cycles"),
    (["--delay", "-1"], "--delay"),
    (["--torque-noise", "-0.1"], "--torque-noise"),
    (["--true-params", "/nonexistent/rig.json"], "rig.json"),
    (["--profile", "no-such-profile"], "no-such-profile"),
    (["--coarse-substeps", "7"], "--coarse-substeps"),
    (["--coarse-substeps", "1", "--friction", "lugre"], "--coarse-substeps"),
    (["--encoder-counts", "1000.5"], "--encoder-counts"),
    (["--torque-gain-error", "-0.01"], "--torque-gain-error"),
    (["--ahrs-bias-walk-deg", "nan"], "--ahrs-bias-walk-deg"),
    (["--ideal-sensors", "--load-noise", "1"], "--load-noise"),
    (["--ideal-sensors", "--encoder-counts", "4096", "--torque-noise", "0"],
     "--torque-noise, --encoder-counts"),
])
def test_bad_arguments(tmp_path, capsys, args, needle):
    out = tmp_path / "x"
    assert main(["generate", "--out", str(out), "--no-progress", *args]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_sensor_options_reach_the_log(tmp_path):
    """Each sensor option sets its SensorConfig field (SI in the sidecar) and is recorded in
    the command that regenerates the run; the encoder option shows in the logged angles."""
    out = tmp_path / "s"
    assert _gen(out, "--encoder-counts", "4096", "--torque-gain-error", "0.02",
                "--ahrs-bias-walk-deg", "0.1", "--torque-noise", "0.001") == 0
    log = read_log(out / "log.csv")
    sens = log.meta["extra"]["sensors"]
    assert sens["encoder_counts"] == 4096.0
    assert sens["torque_gain_error"] == 0.02 and sens["torque_noise"] == 0.001
    assert sens["ahrs_bias_walk"] == pytest.approx(np.radians(0.1), rel=1e-15)
    # 12-bit encoder: every logged angle is a whole number of 2 pi / 4096 steps
    counts = log.theta / (2 * np.pi / 4096)
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
    cmd = json.loads((out / "config.json").read_text())["command"]
    for opt in ("--encoder-counts 4096.0", "--torque-gain-error 0.02",
                "--ahrs-bias-walk-deg 0.1", "--torque-noise 0.001"):
        assert opt in cmd, opt


@pytest.mark.slow
def test_shipped_dataset_regenerates(tmp_path):
    shipped = dataset_dir() / SHIPPED
    cfg = json.loads((shipped / "config.json").read_text())
    argv = cfg["command"].split()[1:]  # drop "hipsim"
    i = argv.index("DIR")
    argv[i] = str(tmp_path / "regen")
    assert main([*argv, "--no-progress"]) == 0
    new = tmp_path / "regen"
    if all((new / n).read_bytes() == (shipped / n).read_bytes() for n in FILES):
        return  # bit-identical (same platform and XLA build)
    # another CPU or XLA build may round differently (FMA contraction); the closed loop is
    # stable, so the run stays within a few encoder counts and the torque noise level
    a, b = read_log(shipped / "log.csv"), read_log(new / "log.csv")
    step = 2 * np.pi / 2**17
    np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=5 * step)
    np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=2e-3)  # 2 mN m < 5 mN m noise
    np.testing.assert_allclose(a.ref_q, b.ref_q, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_library_call_gives_the_cli_table(run_a, tmp_path):
    """``ctrl.generate_log`` on the options' objects gives the table ``hipsim generate`` wrote."""
    import ctrl
    import ident
    from ident.logs.runlog import write_log

    plant = ctrl.default_plant_config(default_true_params())
    profile = ident.builtin_profile("iso14242-walking")
    done = []
    log = ctrl.generate_log(plant, ctrl.SensorConfig.default(), profile, 1, 0,
                            progress=lambda k, n: done.append((k, n)))
    assert done[-1] == (2, 2)  # one warm-up + one logged cycle, counted per cycle
    cli_log = read_log(run_a / "log.csv")
    for field in ("t", "theta", "tau", "load", "attitude", "ref_q", "ref_load"):
        np.testing.assert_array_equal(getattr(log, field), getattr(cli_log, field), field)
    write_log(log, tmp_path / "log.csv")
    assert (tmp_path / "log.csv").read_bytes() == (run_a / "log.csv").read_bytes()


def test_generate_log_rejects_bad_counts():
    import ctrl
    import ident

    plant = ctrl.default_plant_config()
    prof = ident.iso14242_walking()
    with pytest.raises(ValueError, match="cycles"):
        ctrl.generate_log(plant, ctrl.SensorConfig.ideal(), prof, 0, 0)
    with pytest.raises(ValueError, match="skip_cycles"):
        ctrl.generate_log(plant, ctrl.SensorConfig.ideal(), prof, 1, 0, skip_cycles=-1)


@pytest.mark.slow
def test_configs_read_back_from_the_sidecar(run_a):
    """PlantConfig/SensorConfig.from_dict invert what to_runlog writes into ``extra``."""
    from ctrl import PlantConfig, SensorConfig
    from ctrl.rig.true_rig import default_plant_config

    extra = read_log(run_a / "log.csv").meta["extra"]
    plant = PlantConfig.from_dict(extra["plant"], default_true_params())
    assert plant.to_dict() == extra["plant"] == default_plant_config().to_dict()
    sensors = SensorConfig.from_dict(extra["sensors"])
    assert sensors.to_dict() == extra["sensors"] == SensorConfig.default().to_dict()
    lugre = default_plant_config(friction_law="lugre", substeps=9)
    assert PlantConfig.from_dict(lugre.to_dict(), lugre.params).to_dict() == lugre.to_dict()


@pytest.mark.parametrize("change, needle", [
    ({"delay": "1"}, "key 'delay': expected an integer"),
    ({"substeps": 6.0}, "key 'substeps': expected an integer"),
    ({"friction_law": 3}, "key 'friction_law': expected a string"),
    ({"sign_width": [0.25]}, "key 'sign_width': expected a number"),
    ({"lugre_sigma0": [1.0, 2.0]}, "key 'lugre_sigma0': expected a list of 3 numbers"),
    ({"torque_limit": None}, "key 'torque_limit': expected a number"),
    ({"bogus": 1.0}, "unknown key(s) ['bogus']"),
    ({"friction_law": "coulomb"}, "friction_law"),
])
def test_plant_from_dict_names_the_bad_key(change, needle):
    from ctrl import PlantConfig
    from ctrl.rig.true_rig import default_plant_config

    d = {**default_plant_config().to_dict(), **change}
    with pytest.raises(ValueError, match=re.escape(needle)):
        PlantConfig.from_dict(d, default_true_params())
    d = default_plant_config().to_dict()
    del d["hydraulic_tau"]
    with pytest.raises(ValueError, match=re.escape("missing key(s) ['hydraulic_tau']")):
        PlantConfig.from_dict(d, default_true_params())


@pytest.mark.parametrize("change, needle", [
    ({"torque_noise": "0.005"}, "key 'torque_noise': expected a number"),
    ({"load_noise": True}, "key 'load_noise': expected a number"),
    ({"ahrs_noise": -1.0}, "SensorConfig.ahrs_noise: expected a finite value >= 0"),
    ({"extra_noise": 1.0}, "unknown key(s) ['extra_noise']"),
])
def test_sensor_from_dict_names_the_bad_key(change, needle):
    from ctrl import SensorConfig

    with pytest.raises(ValueError, match=re.escape(needle)):
        SensorConfig.from_dict({**SensorConfig.default().to_dict(), **change})
    with pytest.raises(ValueError, match="expected a dict"):
        SensorConfig.from_dict([1.0])


def test_generate_logs_refuses_bad_input_before_it_simulates():
    """The batched generator checks what generate_log checks, and needs a seed."""
    import ctrl
    import ident
    from ctrl.rig.generate import generate_logs

    plant = ctrl.default_plant_config(default_true_params())
    sensors, profile = ctrl.SensorConfig.default(), ident.builtin_profile("sinusoid")
    with pytest.raises(ValueError, match="generate_logs: seeds: expected at least one seed"):
        generate_logs(plant, sensors, profile, 1, [])
    with pytest.raises(ValueError, match=r"generate_logs: cycles: expected an integer >= 1"):
        generate_logs(plant, sensors, profile, 0, [0, 1])


def test_collect_pd_from_info_is_the_logged_controller(run_a):
    """The sidecar's ``extra.collector`` rebuilds the very controller that collected the log
    (equal, so one compiled closed loop serves both), and a malformed one is named."""
    import ident
    from ctrl.rig.collect import collect_pd_from_info
    from ctrl.rig.true_rig import default_collector

    info = json.loads((run_a / "log.json").read_text())["extra"]["collector"]
    again = collect_pd_from_info(ident.default_params(), info)
    assert again == default_collector(ident.iso14242_walking())
    bad = {**info, "kd_Nms_per_rad": [0.04, -0.01, 0.04]}
    with pytest.raises(ValueError, match=r"log\.json: kd_Nms_per_rad: expected 3 finite gains"):
        collect_pd_from_info(ident.default_params(), bad, source="log.json")
    with pytest.raises(ValueError, match=r"missing field\(s\) \['control_period_s'\]"):
        collect_pd_from_info(ident.default_params(),
                             {k: v for k, v in info.items() if k != "control_period_s"})


@pytest.mark.slow
def test_validation_run_shares_the_generations_closed_loop(run_a):
    """``hipsim identify``'s validation run of a generated log (another profile, the rig's
    own collection PD from the sidecar, the profile written with the generation's harmonic
    count) runs the generation's compiled ``sim_init`` and ``sim_run``: ``hipsim pipeline``
    compiles the closed loop once."""
    from ctrl.rig.closed_loop import sim_init, sim_run
    from experiments.cli.identify_report import validation_log
    from ident.model.params_io import params_from_json_dict

    log = read_log(run_a / "log.csv")
    assert _gen(run_a.parent / "again") == 0  # the generation's programs, in this process
    n_init, n_run = sim_init._cache_size(), sim_run._cache_size()
    val = validation_log(log.meta, params_from_json_dict(log.meta["true_params"]), "sinusoid",
                         1.0, 1, 1)
    assert (sim_init._cache_size(), sim_run._cache_size()) == (n_init, n_run)
    assert val.meta["profile"]["name"] == "sinusoid" and val.n_samples == 1000
    assert val.meta["extra"]["collector"] == log.meta["extra"]["collector"]
