"""Profiles: the shipped ISO curve, analytic rates, CSV validation, other samplings."""

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from ident.model.data import dataset_path

DEG = np.pi / 180
HEADER = ["phase", "fe_deg", "aa_deg", "ier_deg", "load_n"]


@pytest.fixture(scope="module")
def iso_table():
    """The shipped CSV as a float array (101, 5), header ``HEADER``."""
    with open(dataset_path("iso14242_walking.csv")) as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == HEADER
    return np.asarray(rows[1:], dtype=np.float64)


def _write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


_angles = jax.jit(lambda profile, t: profile.angles(t)[0])


def _angles_deg(profile, t):
    return np.asarray(_angles(profile, t)) / DEG


def test_iso_profile_reproduces_csv(iso, iso_table):
    t = iso_table[:, 0] * iso.period
    # the 4-harmonic fit reproduces the table to 0.0005 deg (datasets/README.md); the CSV
    # itself is rounded to 0.001 deg, so 0.001 deg is the resolution of the data
    np.testing.assert_allclose(_angles_deg(iso, t), iso_table[:, 1:4], rtol=0, atol=1e-3)
    # the load is interpolated through its samples: exact there (the closing row included)
    np.testing.assert_array_equal(np.asarray(jax.jit(iso.load)(t)), iso_table[:, 4])


@pytest.mark.slow
def test_rates_are_time_derivatives(iso):
    t = iso.sample(200)

    def d_dt(fn):
        return jax.jit(lambda t: jax.jvp(fn, (t,), (jnp.ones_like(t),))[1])(t)

    _, qd, qdd = iso.angles(t)
    # |qd| ~ 3 rad/s, |qdd| ~ 40 rad/s^2: two routes to the same Fourier sums, round-off only
    np.testing.assert_allclose(d_dt(lambda t: iso.angles(t)[0]), qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d_dt(lambda t: iso.angles(t)[1]), qdd, rtol=0, atol=1e-10)
    # load rate is the slope of the interpolation between samples (sample midpoints)
    tm = (np.arange(100) + 0.5) / 100 * iso.period
    np.testing.assert_allclose(
        np.asarray(jax.jit(iso.load_rate)(tm)),
        np.asarray(jax.jit(lambda t: jax.jvp(iso.load, (t,), (jnp.ones_like(t),))[1])(tm)),
        rtol=1e-9, atol=1e-6,  # slopes up to ~1e5 N/s; interpolation round-off only
    )


def _good_rows(iso_table):
    return [[f"{v:.6g}" for v in row] for row in iso_table]


@pytest.mark.parametrize(
    "case, pattern",
    [
        ("missing_column", r"missing column\(s\) \['load_n'\]"),
        ("no_angle_columns", r"expected columns phase, fe_deg"),
        ("extra_column", r"unknown column\(s\) \['knee_deg'\]"),
        ("non_numeric", r"column 'aa_deg', row 6: not a number: 'abc'"),
        ("nan", r"column 'ier_deg', row 8: value is nan"),
        ("non_monotonic", r"column 'phase', row 12: phase .* does not increase"),
        ("open_end_point", r"row 102: end point at phase 1.0 .* does not close"),
        ("deg_looks_like_rad", r"look like radians"),
        ("rad_looks_like_deg", r"column 'fe_rad', row \d+: .* are these degrees"),
        ("negative_load", r"column 'load_n', row 21: negative axial load -5.0 N"),
        ("too_few_samples", r"need at least 3 samples, got 2"),
        ("too_few_for_harmonics", r"n_harmonics: 4 needs at least 9 samples, have 5"),
        ("ragged_row", r"row 4 has 4 fields, header has 5"),
    ],
)
def test_bad_csv_gets_a_clear_error(tmp_path, iso_table, case, pattern):
    header, rows = list(HEADER), _good_rows(iso_table)
    if case == "missing_column":
        header, rows = header[:4], [r[:4] for r in rows]
    elif case == "no_angle_columns":
        header[1] = "flexion"
    elif case == "extra_column":
        header, rows = header + ["knee_deg"], [r + ["0"] for r in rows]
    elif case == "non_numeric":
        rows[4][2] = "abc"
    elif case == "nan":
        rows[6][3] = "nan"
    elif case == "non_monotonic":
        rows[10][0] = rows[9][0]
    elif case == "open_end_point":
        rows[-1][1] = "10.0"
    elif case == "deg_looks_like_rad":
        rows = [[r[0]] + [f"{float(x) * DEG:.6g}" for x in r[1:4]] + [r[4]] for r in rows]
    elif case == "rad_looks_like_deg":
        header = ["phase", "fe_rad", "aa_rad", "ier_rad", "load_n"]
    elif case == "negative_load":
        rows[19][4] = "-5.0"
    elif case == "too_few_samples":
        rows = rows[:2]
    elif case == "too_few_for_harmonics":
        rows = rows[:5]
    elif case == "ragged_row":
        rows[2] = rows[2][:4]
    path = _write(tmp_path / f"{case}.csv", header, rows)
    with pytest.raises(ident.ProfileError, match=pattern) as info:
        ident.load_profile_csv(path)
    assert str(path) in str(info.value)  # every message names the file


def test_good_crafted_csv_loads(tmp_path, iso_table, iso):
    # the same table written back by the test loads (so the bad cases above are the only fault)
    path = _write(tmp_path / "good.csv", HEADER, _good_rows(iso_table))
    p = ident.load_profile_csv(path)
    t = iso.sample(50)
    # the written table is rounded to 6 significant digits: 1e-6 relative of 25 deg
    np.testing.assert_allclose(_angles_deg(p, t), _angles_deg(iso, t), atol=1e-4)


def test_sinusoid_ranges_equal_iso_ranges(iso_table):
    s = ident.sinusoid_profile()
    a = _angles_deg(s, s.sample(4000))  # contains every extreme phase (k/8) exactly
    lo, hi = a.min(axis=0), a.max(axis=0)
    np.testing.assert_allclose(lo, [-18.0, -4.0, -10.0], atol=1e-9)  # round-off of sin/cos
    np.testing.assert_allclose(hi, [25.0, 7.0, 2.0], atol=1e-9)
    # the shipped ISO table has the same ranges up to its 1 % sampling (<= 0.011 deg seen)
    np.testing.assert_allclose(iso_table[:, 1:4].min(axis=0), lo, atol=0.02)
    np.testing.assert_allclose(iso_table[:, 1:4].max(axis=0), hi, atol=0.02)


def test_user_csv_with_other_sampling_in_radians_loads(tmp_path):
    s = ident.sinusoid_profile()
    phase = np.arange(37) / 37
    q = _angles(s, phase)
    rows = [[repr(float(ph)), *(repr(float(x)) for x in qi), repr(1000.0 + 500 * float(ph))]
            for ph, qi in zip(phase, np.asarray(q), strict=True)]
    path = _write(tmp_path / "user.csv", ["phase", "fe_rad", "aa_rad", "ier_rad", "load_n"],
                  rows)
    p = ident.load_profile_csv(path, period=1.2)
    assert p.period == 1.2 and p.name == "user"
    t = np.linspace(0.0, 1.2, 101)
    # the sinusoids are exactly 2-harmonic series: the least-squares fit recovers them to
    # round-off (~1e-15 rad), checked at 1e-12 rad
    np.testing.assert_allclose(_angles_deg(p, t) * DEG, _angles_deg(s.with_period(1.2), t) * DEG,
                               atol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.jit(p.load)(phase * 1.2)), 1000.0 + 500 * phase,
                               rtol=1e-12)  # interpolation at the knots: round-off only
    assert ident.builtin_profile(str(path)).name == "user"


def test_host_evaluation_equals_the_traced_one_for_every_length(iso):
    """Host times go through one chunked program; traced ones inline: the same numbers."""
    import jax

    traced = jax.jit(lambda p, t: (*p.angles(t), p.load(t)))
    for n in (1, 5, 4097):
        t = np.linspace(0.0, 2.3, n)
        host = (*iso.angles(t), iso.load(t))
        inline = traced(iso, jnp.asarray(t))
        for a, b in zip(host, inline, strict=True):
            assert a.shape == b.shape
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-14)
    q, qd, qdd = iso.angles(0.25)  # a scalar time keeps the (3,) shape
    assert q.shape == qd.shape == qdd.shape == (3,)
    assert iso.load(np.zeros((2, 2))).shape == (2, 2)
    assert iso.angles(np.zeros(0))[0].shape == (0, 3)


def test_with_harmonics_keeps_every_value_bit_for_bit():
    """Zero harmonics appended leave the angles, rates, accelerations and load the same bits,
    on the host and traced (each sum over the harmonics only gains exact zeros); fewer
    harmonics than the profile has are refused."""
    import jax

    from ident.model.profiles import ProfileError

    sin = ident.builtin_profile("sinusoid")
    assert sin.n_harmonics == 2 and sin.with_harmonics(2) is sin
    wide = sin.with_harmonics(5)
    assert wide.n_harmonics == 5 and wide.name == sin.name and wide.period == sin.period
    np.testing.assert_array_equal(np.asarray(wide.a)[:, 2:], 0.0)
    t = np.linspace(0.0, 1.7, 1001)
    traced = jax.jit(lambda p, t: (*p.angles(t), p.load(t)))
    for a, b in zip((*sin.angles(t), sin.load(t)), (*wide.angles(t), wide.load(t)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(traced(sin, jnp.asarray(t)), traced(wide, jnp.asarray(t)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ProfileError, match="at least the profile's 2 harmonics, got 1"):
        sin.with_harmonics(1)
