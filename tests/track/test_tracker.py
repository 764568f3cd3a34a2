"""The tracker on synthetic measurements (no rig): consistency, the change alarm, resume, gaps.

The measurements are y = H theta + white noise with a regressor H of the tracked columns'
shapes (a Coulomb column tanh(v / w), a viscous column v, a load column), so the truth and
the Cramer-Rao bound are known exactly.
"""

import json

import numpy as np
import pytest

import ident
from ident.track.data import TrackData, tracked_scales, tracked_values
from ident.track.tracker import ROW_COLUMNS, Tracker, TrackerConfig

SPC = 500  # samples per cycle of the synthetic test (0.5 s at 1 kHz)
NOISE = 5e-3  # [N m] white torque noise of the synthetic data


@pytest.fixture(scope="module")
def params():
    return ident.default_params().replace(screw_coulomb=[0.3, 0.31, 0.29],
                                          screw_viscous=[1e-3] * 3)


def _data(params, k0, n, theta, seed):
    """TrackData of n samples from test sample k0 with the tracked values theta (n, 8)."""
    rng = np.random.default_rng(seed)
    k = np.arange(k0, k0 + n)
    ph = 2 * np.pi * k / SPC
    v = 30 * np.sin(ph[:, None] + np.array([0.0, 2.1, 4.2]))  # screw rates [rad/s]
    load = 1500 + 1000 * np.sin(2 * ph) ** 2
    H = np.zeros((n, 3, 8))
    H[:, :, 0] = (load[:, None] * np.array([40.0, 35.0, 30.0])) * np.sign(v)  # c_F [N m/m]
    H[:, :, 1] = 0.1 * np.sign(v)  # c_0
    for i in range(3):
        H[:, i, 2 + i] = np.tanh(v[:, i] / 0.5)
        H[:, i, 5 + i] = v[:, i]
    y = np.einsum("nmp,np->nm", H, theta) + NOISE * rng.normal(size=(n, 3))
    mask = np.abs(v) >= 10.0
    return TrackData(k=k, H=H, y=y, mask=mask, theta_d=v, load=load)


def _truth(params, n, step_at=None, step=0.0):
    th = np.tile(tracked_values(params), (n, 1))
    if step_at is not None:
        th[step_at:, 0] *= 1 + step
    return th


def test_per_cycle_std_is_the_cramer_rao_bound_and_honest(params):
    cfg = TrackerConfig(samples_per_cycle=SPC, window=100, sensor_noise_std=NOISE)
    trk = Tracker(params, cfg)
    n = 40 * SPC
    rows = trk.process(_data(params, 0, n, _truth(params, n), 0))
    assert [r["cycle"] for r in rows] == list(range(40))  # closed at its last window
    assert set(rows[0]) == set(ROW_COLUMNS)
    c = np.array([r["c_F"] for r in rows])
    s = np.array([r["c_F_std"] for r in rows])
    crb = np.array([r["c_F_crb"] for r in rows])
    # white noise of the stated size: the stated std is the bound up to the noise estimate
    # (its relative error is about 1/sqrt(2 n) = 2 % for the 1,000 rows of a cycle)
    np.testing.assert_allclose(s, crb, rtol=0.08)
    # and it is honest: the scatter over 40 cycles matches it (the sample std of 40 values
    # has a relative std of 11 %: a 35 % band is 3 of those)
    truth = tracked_values(params)[0]
    assert abs(np.std(c - truth) / s.mean() - 1) < 0.35
    assert not any(r["alarm"] for r in rows)  # no change, no alarm
    # mu_h: what remains of c_F after the thrust share, so several times c_F's relative std
    mu, mu_s = np.array([r["mu_h"] for r in rows]), np.array([r["mu_h_std"] for r in rows])
    assert np.all(mu_s / mu > 2 * s / c)


def test_a_step_raises_the_alarm_and_the_filter_restarts_from_it(params):
    cfg = TrackerConfig(samples_per_cycle=SPC, window=100, sensor_noise_std=NOISE)
    trk = Tracker(params, cfg)
    n, k_step = 20 * SPC, 10 * SPC + 230
    rows = trk.process(_data(params, 0, n, _truth(params, n, k_step, 0.3), 1))
    alarms = [r["cycle"] for r in rows if r["alarm"]]
    assert alarms == [10]
    truth = tracked_values(params)[0] * 1.3
    for r in rows[11:14]:  # 1 to 3 cycles after the step
        assert abs(r["kf_c_F"] - truth) < 2 * r["kf_c_F_std"]  # inside its band
    before = rows[9]
    assert abs(before["kf_c_F"] / tracked_values(params)[0] - 1) < 4 * before["kf_c_F_std"] / \
        tracked_values(params)[0]


def test_resume_from_the_state_gives_the_same_rows(params):
    cfg = TrackerConfig(samples_per_cycle=SPC, window=100, sensor_noise_std=NOISE)
    n = 6 * SPC
    d = _data(params, 0, n, _truth(params, n), 2)
    whole = Tracker(params, cfg).process(d)
    a = Tracker(params, cfg)
    cut = 2 * SPC + 137  # mid-window, mid-cycle
    first = a.process(TrackData(*(x[:cut] for x in d)))
    state = json.loads(json.dumps(a.state_dict()))  # through JSON, as the state file
    b = Tracker(params, cfg, state)
    rest = b.process(TrackData(*(x[cut:] for x in d)))
    got = first + rest
    assert [r["cycle"] for r in got] == [r["cycle"] for r in whole]
    for r, w in zip(got, whole, strict=True):
        for c in ROW_COLUMNS:
            # the same samples in the same order; only the window sums' bookkeeping is split
            np.testing.assert_allclose(r[c], w[c], rtol=1e-9, atol=1e-15, err_msg=c)


def test_data_out_of_order_is_refused_and_a_gap_widens_the_band(params):
    cfg = TrackerConfig(samples_per_cycle=SPC, window=100, sensor_noise_std=NOISE)
    trk = Tracker(params, cfg)
    n = 3 * SPC - 50
    trk.process(_data(params, 0, n, _truth(params, n), 3))
    with pytest.raises(ValueError, match="expected 1450"):
        trk.process(_data(params, 2000, 100, _truth(params, 100), 4))
    p_before = np.diag(trk.P).copy()
    rows = trk.gap(10 * SPC)
    assert [r["cycle"] for r in rows] == [2]  # the open cycle closes
    q = np.diag(trk.Q)
    grown = np.diag(trk.P) - p_before
    # the random walk from the last filtered sample (1400: the 50 after it wait for their
    # window) to the gap's end
    np.testing.assert_allclose(grown, (10 * SPC - 1400) * q, rtol=1e-9)


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="reset"):
        TrackerConfig(reset=("mu",))
    with pytest.raises(ValueError, match="window"):
        TrackerConfig(window=300)
    assert tracked_scales(ident.default_params()).shape == (8,)
