"""Parameter files: exact round trip, one test per rejection, overwrite guard, paper values."""

import copy
import json

import numpy as np
import pytest

import ident
from ident.model.params import FIELD_DOCS


@pytest.fixture(scope="module")
def good(params):
    """A valid JSON dict of the default parameters (deep-copy before editing)."""
    return ident.params_to_json_dict(params)


def _load(tmp_path, d, name="p.json"):
    path = tmp_path / name
    path.write_text(json.dumps(d))
    return path, lambda: ident.load_params(path)


@pytest.mark.slow
def test_exact_round_trip(tmp_path, params):
    p = params.replace(slider_coulomb=[1.0 / 3.0, 2.5e-7, np.pi], screw_viscous=[0.1, 0.2, 0.3],
                       conv=ident.Conventions(home_offset_deg=31.5))
    path = ident.save_params(p, tmp_path / "p.json", description="round trip")
    q = ident.load_params(path)
    assert q.conv == p.conv
    for name in FIELD_DOCS:
        a, b = np.asarray(getattr(p, name)), np.asarray(getattr(q, name))
        assert a.dtype == b.dtype == np.float64
        np.testing.assert_array_equal(a, b)  # shortest-repr floats: bit-identical
    d = json.loads(path.read_text())
    assert d["schema"] == "hipsim.params/1" and d["units"] == "SI"
    assert d["fields"]["screw_inertia"]["unit"] == "kg m^2"
    assert ident.params_to_json_dict(q, description="round trip") == d


def _edit(good, fn):
    d = copy.deepcopy(good)
    fn(d)
    return d


@pytest.mark.parametrize(
    "case, edit, pattern",
    [
        ("unknown_key", lambda d: d["fields"].update(lever_colour={"value": 1.0, "unit": "1"}),
         r"fields: unknown key\(s\) \['lever_colour'\]"),
        ("unknown_top_key", lambda d: d.update(extra=1),
         r"top level: unknown key\(s\) \['extra'\]"),
        ("missing_key", lambda d: d["fields"].pop("slider_mass"),
         r"fields: missing key\(s\) \['slider_mass'\]"),
        ("missing_unit", lambda d: d["fields"]["hip_mu"].pop("unit"),
         r"field 'hip_mu': missing key\(s\) \['unit'\]"),
        ("wrong_unit", lambda d: d["fields"]["lever_length"].update(unit="mm"),
         r"field 'lever_length': expected unit 'm' \(SI\), got 'mm'"),
        ("wrong_shape", lambda d: d["fields"]["heights"].update(value=[0.899, 0.49, 0.1]),
         r"field 'heights': expected shape \(2,\), got \(3,\)"),
        ("ragged", lambda d: d["fields"]["lever_inertia"].update(value=[[1.0], 2.0, 3.0]),
         r"field 'lever_inertia': expected shape \(3,\)"),
        ("non_numeric", lambda d: d["fields"]["gravity"].update(value="9.8"),
         r"field 'gravity': expected a number or a list of numbers, got str"),
        ("boolean", lambda d: d["fields"]["hip_mu"].update(value=True),
         r"field 'hip_mu': expected a number .* got bool"),
        ("nan", lambda d: d["fields"]["thrust_mu"].update(value=float("nan")),
         r"field 'thrust_mu': expected finite numbers, got nan"),
        ("inf", lambda d: d["fields"]["screw_coulomb"].update(value=[0.0, float("inf"), 0.0]),
         r"field 'screw_coulomb': expected finite numbers"),
        ("negative_mass", lambda d: d["fields"]["slider_mass"].update(value=-3.0),
         r"field 'slider_mass': expected >= 0 \[kg\]"),
        ("negative_inertia", lambda d: d["fields"]["platform_inertia"].update(
            value=[0.2, -0.2, 0.3]), r"field 'platform_inertia': expected >= 0 \[kg m\^2\]"),
        ("negative_friction", lambda d: d["fields"]["screw_viscous"].update(
            value=[0.0, -1e-3, 0.0]), r"field 'screw_viscous': expected >= 0 \[N m s/rad\]"),
        ("negative_radius", lambda d: d["fields"]["hip_radius"].update(value=-0.015),
         r"field 'hip_radius': expected >= 0 \[m\]"),
        ("zero_lead", lambda d: d["fields"]["screw_lead"].update(value=0.0),
         r"field 'screw_lead': expected > 0 \[m\]"),
        ("zero_width", lambda d: d["fields"]["screw_width"].update(value=0.0),
         r"field 'screw_width': expected > 0 \[rad/s\]"),
        ("heights_order", lambda d: d["fields"]["heights"].update(value=[0.49, 0.899]),
         r"field 'heights': expected upper height h1 > lower height h2"),
        ("triangle", lambda d: d["fields"]["lever_inertia"].update(value=[0.01, 0.01, 0.05]),
         r"field 'lever_inertia': principal inertias .* triangle inequality"),
        ("lever_too_short", lambda d: d["fields"]["lever_length"].update(value=0.1),
         r"field 'lever_length': lever too short: l = 0.1 m must exceed \|E - e\| = 0.121"),
        # reaches |E - e| but not the offset home pose (distance there ~0.156 m)
        ("lever_misses_home", lambda d: d["fields"]["lever_length"].update(value=0.15),
         r"field 'lever_length': home pose q = 0 leaves the workspace at sample 0, leg \d"),
        ("singular_home", lambda d: d["conventions"].update(home_offset_deg=0.0),
         r"conventions.home_offset_deg: .*J_b singularity"),
        ("bad_signs", lambda d: d["conventions"].update(gait_signs=[-1.0, 0.5, 1.0]),
         r"conventions.gait_signs: expected entries \+1 or -1"),
        ("bad_lever_model", lambda d: d["conventions"].update(lever_model="paper"),
         r"conventions: Conventions.lever_model"),
        ("schema", lambda d: d.update(schema="hipsim.params/0"),
         r"schema: expected 'hipsim.params/1'"),
        ("units", lambda d: d.update(units="mm"), r"units: expected 'SI', got 'mm'"),
    ],
)
def test_rejects_bad_file_naming_file_and_field(tmp_path, good, case, edit, pattern):
    path, load = _load(tmp_path, _edit(good, edit), f"{case}.json")
    with pytest.raises(ident.ParamsFileError, match=pattern) as info:
        load()
    assert str(info.value).startswith(f"{path}: ")  # the message names the file


def test_untouched_file_loads(tmp_path, good, params):
    # the rejection cases above differ from this good file only by their edit
    _, load = _load(tmp_path, copy.deepcopy(good))
    np.testing.assert_array_equal(np.asarray(load().lever_length), np.asarray(params.lever_length))


def test_not_json_and_missing_file(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(ident.ParamsFileError, match=r"broken.json: not valid JSON"):
        ident.load_params(path)
    with pytest.raises(FileNotFoundError, match=r"nope.json: no such parameter file"):
        ident.load_params(tmp_path / "nope.json")


def test_validate_params_on_object(params):
    ident.validate_params(params)
    with pytest.raises(ident.ParamsFileError, match=r"<Params>: field 'lever_mass'"):
        ident.validate_params(params.replace(lever_mass=-1.0))
    with pytest.raises(ident.ParamsFileError, match=r"field 'slider_coulomb': expected shape"):
        ident.validate_params(params.replace(slider_coulomb=1.0))
    with pytest.raises(ident.ParamsFileError, match=r"<dict>: field 'hip_mu'"):
        d = ident.params_to_json_dict(params)
        d["fields"]["hip_mu"]["value"] = -0.1
        ident.params_from_json_dict(d)


def test_overwrite_refused_and_allowed(tmp_path, params):
    path = ident.save_params(params, tmp_path / "p.json")
    before = path.read_text()
    with pytest.raises(FileExistsError, match="overwrite=True"):
        ident.save_params(params.replace(hip_mu=0.1), path)
    assert path.read_text() == before
    ident.save_params(params.replace(hip_mu=0.1), path, overwrite=True)
    assert float(ident.load_params(path).hip_mu) == 0.1
    # no temporary file is left behind
    assert sorted(x.name for x in tmp_path.iterdir()) == ["p.json"]


def test_save_refuses_invalid_params(tmp_path, params):
    with pytest.raises(ident.ParamsFileError, match="field 'thrust_mu'"):
        ident.save_params(params.replace(thrust_mu=-1.0), tmp_path / "p.json")
    assert not (tmp_path / "p.json").exists()


# The paper's Tables 1 and 2 in the paper's own units (mm, kg, kg mm^2); converted below.
PAPER_TABLE_MM = {
    "lever_length": 328.0,
    "platform_radius": 144.0,
    "base_radius": 265.0,
    "heights": [899.0, 490.0],
    "screw_lead": 10.0,
    "hip_radius": 15.0,
    "thrust_radius": 64.0,
}
PAPER_TABLE_KG_MM2 = {
    "lever_inertia": [26395.81, 26339.29, 480.07],
    "screw_inertia": 54.91,
    "platform_inertia": [248030.50, 249940.25, 386502.35],
}
PAPER_TABLE_SI = {
    "lever_mass": 1.43, "slider_mass": 3.00, "gravity": 9.8, "hip_mu": 0.095, "thrust_mu": 0.025,
}


def test_defaults_equal_the_paper_table_in_si(params):
    expected = {k: np.asarray(v) * 1e-3 for k, v in PAPER_TABLE_MM.items()}
    expected |= {k: np.asarray(v) * 1e-6 for k, v in PAPER_TABLE_KG_MM2.items()}
    expected |= {k: np.asarray(v) for k, v in PAPER_TABLE_SI.items()}
    for name, value in expected.items():
        # unit conversion of decimal values: one rounding each, 1e-15 relative
        np.testing.assert_allclose(np.asarray(getattr(params, name)), value, rtol=1e-15,
                                   err_msg=name)
    # the friction the paper declares but does not quantify is zero in its configuration
    for name in ("spherical_coulomb", "universal_coulomb", "slider_coulomb", "screw_coulomb",
                 "spherical_viscous", "universal_viscous", "slider_viscous", "screw_viscous"):
        assert not np.asarray(getattr(params, name)).any(), name
