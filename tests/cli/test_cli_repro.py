"""``hipsim repro``: documented JSON keys, numbers against the paper, plots."""

import contextlib
import io
import json

import pytest

from experiments import cli
from experiments.cli import cmd_repro

KEYS = ["max_slider_displacement_mm", "max_slider_velocity_mm_s",
        "max_slider_acceleration_mm_s2"]


@pytest.fixture(scope="module")
def report():
    """The JSON report of ``hipsim repro --json`` (computed once for the module; capsys is
    function-scoped, so stdout is captured with redirect_stdout here)."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["repro", "--json"])
    assert rc == 0
    return json.loads(buf.getvalue())  # fails unless stdout is exactly one JSON document


TORQUE_PARTS = ["platform", "platform_plus_hip_friction", "lever", "slider", "screw", "total"]


@pytest.mark.slow
def test_json_has_the_documented_keys(report):
    assert sorted(report) == ["dynamics", "kinematics", "paper"]
    assert list(report["paper"]) == KEYS + ["torque_parts_max_Nmm"]
    for part in ("kinematics", "paper"):
        assert all(k in report[part] for k in KEYS)
        disp = report[part]["max_slider_displacement_mm"]
        assert sorted(disp) == ["m1", "m2"]
        assert all(len(disp[j]) == 3 for j in ("m1", "m2"))
        assert len(report[part]["max_slider_velocity_mm_s"]) == 3
        assert len(report[part]["max_slider_acceleration_mm_s2"]) == 3
    assert report["paper"] == {k: cmd_repro.PAPER[k] for k in KEYS + ["torque_parts_max_Nmm"]}
    for part in (report["dynamics"], report["paper"]):
        torque = part["torque_parts_max_Nmm"]
        assert list(torque) == TORQUE_PARTS
        assert all(len(v) == 3 for v in torque.values())


@pytest.mark.slow
def test_torque_parts_obey_the_identities(report):
    t = report["dynamics"]["torque_parts_max_Nmm"]
    for s in t["slider"]:
        # slider part = p/(2 pi) 2 m_L (Ldd + g) >= gravity floor 93.6 N mm where Ldd >= 0
        assert s > 93.6
    paper = report["paper"]["torque_parts_max_Nmm"]
    for ours, meas in zip(t["total"], paper["total"], strict=True):
        # eqs. 7-16 with the published parameters fall far short of the measured totals
        # (MODEL.md: roughly 300-480 N mm against 743-850 N mm)
        assert 250.0 < ours < 0.7 * meas

@pytest.mark.slow
def test_displacements_within_two_percent_of_the_paper(report):
    ours = report["kinematics"]["max_slider_displacement_mm"]
    paper = report["paper"]["max_slider_displacement_mm"]
    for a, b in zip(ours["m1"], paper["m1"], strict=True):
        # MODEL.md: displacements depend only on the angle ranges -> within about 2 %
        assert abs(a - b) <= 0.02 * b, (a, b)
    # both model and paper put m2 exactly h1 - h2 = 409 mm below m1 (so the same mm error)
    for a1, a2, b1, b2 in zip(ours["m1"], ours["m2"], paper["m1"], paper["m2"], strict=True):
        assert abs((a1 - a2) - 409.0) < 1e-9  # float64 round-off of ~600 mm values
        assert abs((b1 - b2) - 409.0) < 1e-9  # the paper's two-decimal values, exactly


@pytest.mark.slow
def test_rates_are_plausible_not_tuned(report):
    # timing of the ISO curves is not public: only the order of magnitude is checked
    for key in KEYS[1:]:
        for a, b in zip(report["kinematics"][key], report["paper"][key], strict=True):
            assert 0.5 * b < a < 2.0 * b, (key, a, b)


@pytest.mark.slow
def test_text_output_lists_paper_and_reason(capsys):
    assert cli.main(["repro"]) == 0
    out = capsys.readouterr().out
    assert "665.58" in out and "2152.40" in out  # paper values side by side
    assert "timing" in out and "not public" in out
    assert len([ln for ln in out.splitlines() if "[mm" in ln]) == 12  # 6 + 3 + 3 rows
    assert len([ln for ln in out.splitlines() if "[N mm]" in ln]) == 18  # 6 parts x 3 screws
    assert "850.00" in out and "never quantifies" in out


@pytest.mark.slow
def test_plot_writes_png(tmp_path, capsys):
    assert cli.main(["repro", "--json", "--plot", str(tmp_path / "fig")]) == 0
    captured = capsys.readouterr()
    json.loads(captured.out)  # still only JSON on stdout
    pngs = sorted((tmp_path / "fig").glob("*.png"))
    assert pngs, "no PNG written"
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size > 10_000  # three panels of curves, not an empty canvas
        assert str(p) in captured.err


def test_report_builder_is_extensible():
    fake = {"kinematics": {"max_slider_velocity_mm_s": [1.0, 2.0, 3.0]}}
    rep = cmd_repro.build_report(fake)
    assert rep["paper"] == {"max_slider_velocity_mm_s": cmd_repro.PAPER["max_slider_velocity_mm_s"]}
    with pytest.raises(KeyError, match="add it to PAPER"):
        cmd_repro.build_report({"extra": {"not_in_the_paper": [1.0]}})
    rows = cmd_repro.comparison_rows(rep)
    assert [r["screw"] for r in rows] == [1, 2, 3]
    assert rows[0]["diff"] == pytest.approx(1.0 - 275.15)


def test_bad_params_file_is_a_clean_cli_error(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert cli.main(["repro", "--params", str(bad)]) == 2
    assert "bad.json" in capsys.readouterr().err
