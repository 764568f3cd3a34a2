"""The friction tracker: a random-walk Kalman filter with change alarms, and per-cycle fits.

Input: :class:`ident.track.data.TrackData` of consecutive samples (any number of calls, each
continuing the previous one or after a declared gap). The filter works on the scaled
coordinates u = theta / scale (:func:`ident.track.data.tracked_scales`):

- **Random walk** (:mod:`ident.track.kalman`): per sample the prior covariance grows by
  Q = diag((walk_rel / sqrt(samples per cycle))^2): ``walk_rel`` is the relative std by
  which a coordinate may wander per cycle.
- **Change alarm**: the samples are taken in windows of ``window`` samples. Before a window
  updates the filter, the window's own least-squares information (A_w, b_w) is tested
  against the filter's prediction: the score g = b_w - A_w x has covariance
  A_w + A_w P A_w if nothing changed, and chi2 = g^T (A_w + A_w P A_w)^-1 g > ``alarm_chi2``
  raises an alarm. On an alarm the coordinates in ``reset`` (default c_F: the specimen)
  forget what they knew (their rows and columns of P replaced by the prior
  ``prior_rel^2``), so that after a step in mu_h the estimate is the least-squares estimate
  of the samples since the window of the step, whatever came before.
- **Noise**: R = diag of each screw's residual variance, estimated from the first call's
  batch fit (or given as ``noise_std``).

Per cycle (``cycle = k // samples_per_cycle`` of the test-sample index k) the tracker also
fits the cycle alone (feasible generalised least squares: each screw's noise variance from
its residuals of the cycle), which gives c_F, c_0, mu_h (:func:`ident.track.data.specimen_mu`)
and the screw terms with their std, and the Cramer-Rao bound of the same samples at the
sensor's torque noise ``sensor_noise_std`` (the bound of an unbiased estimate from that
cycle's torque data, the inertias and the rest of the model known).

State is a plain-JSON dict (:meth:`Tracker.state_dict`), so a long run can be resumed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ident.core.aot import exported_jit
from ident.model.params import Params
from ident.track.data import TRACKED_NAMES, TrackData, specimen_mu, tracked_scales, tracked_values
from ident.track.kalman import KFState, kf_step

__all__ = ["TrackerConfig", "Tracker", "ROW_COLUMNS", "cycle_fit"]

_P = len(TRACKED_NAMES)
_SHORT = ("c_F", "c_0", "fc0", "fc1", "fc2", "b0", "b1", "b2")


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of :class:`Tracker` (plain values; SI).

    Attributes:
        walk_rel: relative random-walk std per cycle, one number or 8 (order of
            :data:`ident.track.data.TRACKED_NAMES`). Default 1e-4 for c_F (the specimen:
            its steps are caught by the alarm; on 1,000 no-drift cycles of the simulated
            rig the filter's mu_h then stays within a 0.36 % range, 1.4 % with 1e-3) and
            1e-3 for the screw terms (their warm-up is slow and smooth).
        alpha: fading-memory factor >= 1 applied per sample (1: none).
        window: samples per alarm window (>= 10).
        alarm_chi2: chi-square threshold of the window test (7 or 8 degrees of freedom:
            under the model 60 would be a false-alarm probability of 5e-10 per window; the
            default 150 leaves room for the model error, which puts the no-drift windows of
            the simulated rig at chi2 up to about 80).
        reset: names of the coordinates that forget on an alarm.
        prior_rel: relative prior std of a coordinate at the start and after a reset.
        noise_std: [N m] torque noise std per screw for the filter; None: estimated.
        sensor_noise_std: [N m] the torque sensor's noise std, for the Cramer-Rao bound.
        samples_per_cycle: control samples per profile cycle (1000 for the ISO cycle at
            1 kHz).
        sample_rate_hz: [Hz] the logs' sample rate (cycle start times).
        hold_c0: hold c_0 (the thrust bearing's constant moment r_t mu_t m_m g) at the
            offline fit instead of tracking it (the default: the thrust-bearing share of
            c_F is then an assumption, and mu_h = (c_F - c_0 / (m_m g)) / r_h has the
            relative std of c_F times c_F / (r_h mu_h)).
    """

    walk_rel: float | tuple = (1e-4,) + (1e-3,) * 7
    alpha: float = 1.0
    window: int = 100
    alarm_chi2: float = 150.0
    reset: tuple = ("c_F",)
    prior_rel: float = 0.5
    noise_std: float | None = None
    sensor_noise_std: float = 5e-3
    samples_per_cycle: int = 1000
    sample_rate_hz: float = 1000.0
    hold_c0: bool = True

    def __post_init__(self):
        w = np.broadcast_to(np.asarray(self.walk_rel, dtype=np.float64), (_P,))
        if not np.all(np.isfinite(w) & (w >= 0)):
            raise ValueError(f"TrackerConfig.walk_rel: expected finite values >= 0, got "
                             f"{self.walk_rel!r}")
        checks = [("alpha", self.alpha >= 1), ("window", isinstance(self.window, int)
                                                  and self.window >= 10),
                  ("alarm_chi2", self.alarm_chi2 > 0), ("prior_rel", self.prior_rel > 0),
                  ("sensor_noise_std", self.sensor_noise_std > 0),
                  ("samples_per_cycle", isinstance(self.samples_per_cycle, int)
                   and self.samples_per_cycle >= 1),
                  ("noise_std", self.noise_std is None or self.noise_std > 0)]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"TrackerConfig.{name}: invalid value {getattr(self, name)!r}")
        bad = [r for r in self.reset if r not in TRACKED_NAMES]
        if bad:
            raise ValueError(f"TrackerConfig.reset: unknown coordinate(s) {bad}; expected "
                             f"names from {TRACKED_NAMES}")
        if self.samples_per_cycle % self.window:
            raise ValueError(f"TrackerConfig.window: {self.window} must divide "
                             f"samples_per_cycle = {self.samples_per_cycle}")
        object.__setattr__(self, "reset", tuple(self.reset))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["walk_rel"] = np.broadcast_to(np.asarray(self.walk_rel, float), (_P,)).tolist()
        d["reset"] = list(self.reset)
        return d

    @classmethod
    def from_dict(cls, d) -> TrackerConfig:
        d = dict(d)
        d["walk_rel"] = tuple(d["walk_rel"])
        d["reset"] = tuple(d["reset"])
        return cls(**d)


ROW_COLUMNS = (
    ["cycle", "t_start_s", "n_rows", "complete", "alarm", "chi2_max"]
    + [f"{n}{s}" for n in _SHORT for s in ("", "_std", "_crb")]
    + ["mu_h", "mu_h_std", "mu_h_crb"]
    + [f"kf_{n}{s}" for n in _SHORT for s in ("", "_std")]
    + ["kf_mu_h", "kf_mu_h_std", "noise_std0", "noise_std1", "noise_std2"])
"""Columns of a per-cycle row (SI; ``*_std`` the stated std, ``*_crb`` the one-cycle
Cramer-Rao bound at the sensor noise; ``kf_*`` the filter at the cycle's end; fc = screw
Coulomb [N m], b = screw viscous [N m s/rad], c_F [m], c_0 [N m], mu_h [1])."""


def _window_sums(H, y, m):
    """Per-screw sums over one window: A (3, P, P), b (3, P), c (3,), n (3,) (unweighted)."""
    w = m.astype(jnp.float64)
    A = jnp.einsum("nmp,nm,nmq->mpq", H, w, H)
    b = jnp.einsum("nmp,nm,nm->mp", H, w, y)
    c = jnp.einsum("nm,nm->m", w, y * y)
    return A, b, c, jnp.sum(w, axis=0)


@exported_jit
def _run_windows(x, P, Hw, yw, mw, valid, Q, r, alpha, chi2_thr, reset, prior_var):
    """Scan over windows: alarm test, reset, then the per-sample filter over the window."""
    keep = 1.0 - reset

    def window(carry, xs):
        x, P = carry
        H, y, m, ok = xs
        A_s, b_s, c_s, n_s = _window_sums(H, y, m)
        A = jnp.einsum("mpq,m->pq", A_s, 1.0 / r)
        b = jnp.einsum("mp,m->p", b_s, 1.0 / r)
        g = b - A @ x
        C = A + A @ P @ A
        eps = 1e-12 * (jnp.trace(C) / _P + 1e-300)
        chi2 = g @ jnp.linalg.solve(C + eps * jnp.eye(_P), g)
        alarm = ok & (chi2 > chi2_thr)
        P_reset = keep[:, None] * P * keep[None, :] + jnp.diag(reset * prior_var)
        P1 = jnp.where(alarm, P_reset, P)
        # where in the window did it change? The split s maximising the likelihood gain
        # sum_j G_j(s)^2 / I_j(s) of a change of the reset coordinates j after s (G, I: the
        # score and information of the samples from s on). The samples before s are left
        # out of the restarted filter (they belong to before the change).
        w = m.astype(jnp.float64) / r[None, :]
        res = y - jnp.einsum("nmp,p->nm", H, x)
        G = jnp.einsum("nmp,nm->np", H, w * res)  # (W, P)
        Ii = jnp.einsum("nmp,nm->np", H * H, w)
        Gs = jnp.cumsum(G[::-1], axis=0)[::-1]  # from s on
        Is = jnp.cumsum(Ii[::-1], axis=0)[::-1]
        gain = jnp.sum(reset[None, :] * Gs**2 / jnp.maximum(Is, 1e-300), axis=1)
        split = jnp.argmax(gain)
        keep_rows = jnp.where(alarm, jnp.arange(H.shape[0]) >= split, True)
        m = m & keep_rows[:, None]

        def sample(s, xs):
            Hk, yk, mk = xs
            s, _ = kf_step(s, Hk, yk, Q, r, mk, alpha)
            return s, None

        s, _ = lax.scan(sample, KFState(x=x, P=P1), (H, y, m))
        x2 = jnp.where(ok, s.x, x)
        P2 = jnp.where(ok, s.P, P)
        return (x2, P2), (x2, P2, alarm, chi2, A_s, b_s, c_s, n_s)

    (x, P), outs = lax.scan(window, (x, P), (Hw, yw, mw, valid))
    return x, P, outs


_CHUNK_WINDOWS = 50  # windows per compiled call (fixed shape: one compilation)


def cycle_fit(A_s, b_s, c_s, n_s, r0, sensor_var, free=None):
    """Per-cycle feasible GLS from per-screw sums (scaled coordinates).

    Args:
        A_s (3, P, P), b_s (3, P), c_s (3,), n_s (3,): unweighted per-screw sums of the
            cycle's gated rows (H^T H, H^T y, y^T y, count).
        r0: (3,) first-pass noise variances (the filter's R).
        sensor_var: the sensor's torque noise variance (the bound).
        free: (P,) bool, the coordinates fitted (the others are zero with zero variance);
            None: all.

    Returns:
        (u (P,), cov (P, P) with each screw's residual variance, crb (P, P) at the sensor
        noise, r_hat (3,) residual variances); NaN when the cycle does not determine u.
    """
    n_p = A_s.shape[-1]
    f = np.ones(n_p, bool) if free is None else np.asarray(free, bool)
    A_s, b_s = A_s[:, f][:, :, f], b_s[:, f]
    A0 = np.einsum("mpq,m->pq", A_s, 1.0 / r0)
    out_u, out_cov, out_crb = np.zeros(n_p), np.zeros((n_p, n_p)), np.zeros((n_p, n_p))
    if not np.abs(A0).max() > 0 or np.linalg.matrix_rank(A0, tol=1e-10 * np.abs(A0).max()) \
            < int(f.sum()):
        nan = np.full((n_p, n_p), np.nan)
        return np.full(n_p, np.nan), nan, nan, np.full(3, np.nan)
    u0 = np.linalg.solve(A0, np.einsum("mp,m->p", b_s, 1.0 / r0))
    rss = c_s - 2 * b_s @ u0 + np.einsum("p,mpq,q->m", u0, A_s, u0)
    dof = np.maximum(n_s - f.sum() / 3.0, 1.0)
    r_hat = np.maximum(rss / dof, 1e-30)
    A = np.einsum("mpq,m->pq", A_s, 1.0 / r_hat)
    cov = np.linalg.inv(A)
    out_u[f] = cov @ np.einsum("mp,m->p", b_s, 1.0 / r_hat)
    out_cov[np.ix_(f, f)] = cov
    out_crb[np.ix_(f, f)] = np.linalg.inv(A_s.sum(axis=0) / sensor_var)
    return out_u, out_cov, out_crb, r_hat


class Tracker:
    """The streaming tracker (host object around the jitted filter; see the module doc).

    Args:
        params: the offline fit (initial tracked values, scales, and the mu_h assumptions).
        config: :class:`TrackerConfig`.
        state: a :meth:`state_dict` to resume from (None: a fresh start).
    """

    def __init__(self, params: Params, config: TrackerConfig | None = None,
                 state: dict | None = None):
        self.params = params
        self.config = TrackerConfig() if config is None else config
        c = self.config
        self.scale = tracked_scales(params)
        walk = np.broadcast_to(np.asarray(c.walk_rel, float), (_P,)) * \
            np.abs(tracked_values(params)) / self.scale
        self.free = np.ones(_P, bool)
        if c.hold_c0:
            self.free[1] = False
            walk = walk * self.free
        self.Q = np.diag(walk**2 / c.samples_per_cycle)
        self.reset = np.array([n in c.reset for n in TRACKED_NAMES], dtype=np.float64)
        u0 = tracked_values(params) / self.scale
        self.prior_var = (c.prior_rel * np.maximum(np.abs(u0), 1e-3)) ** 2 * self.free
        self.u_held = np.where(self.free, 0.0, u0)
        if state is None:
            self.x, self.P = u0, np.diag(self.prior_var)
            self.r = None if c.noise_std is None else np.full(3, c.noise_std**2)
            self.k_next = None  # next expected test-sample index
            self.left = None    # samples (< window) not yet processed
            self.acc = None     # open cycle: {"cycle", sums, alarm, chi2}
        else:
            self._load(state)

    # ----------------------------------------------------------------------- state

    def state_dict(self) -> dict:
        """Plain-JSON state (resumable with ``Tracker(params, config, state)``)."""
        def lst(a):
            return None if a is None else np.asarray(a).tolist()

        left = None if self.left is None else {f: lst(getattr(self.left, f))
                                              for f in TrackData._fields}
        acc = None if self.acc is None else {k: (lst(v) if isinstance(v, np.ndarray) else v)
                                             for k, v in self.acc.items()}
        return {"x": lst(self.x), "P": lst(self.P), "r": lst(self.r), "k_next": self.k_next,
                "left": left, "acc": acc, "config": self.config.to_dict()}

    def _load(self, s):
        self.x, self.P = np.asarray(s["x"]), np.asarray(s["P"])
        self.r = None if s["r"] is None else np.asarray(s["r"])
        self.k_next = s["k_next"]
        if s["left"] is None:
            self.left = None
        else:
            d = s["left"]
            self.left = TrackData(k=np.asarray(d["k"], np.int64).reshape(-1),
                                  H=np.asarray(d["H"], float).reshape(-1, 3, _P),
                                  y=np.asarray(d["y"], float).reshape(-1, 3),
                                  mask=np.asarray(d["mask"], bool).reshape(-1, 3),
                                  theta_d=np.asarray(d["theta_d"], float).reshape(-1, 3),
                                  load=np.asarray(d["load"], float).reshape(-1))
        self.acc = None
        if s["acc"] is not None:
            a = s["acc"]
            self.acc = {"cycle": int(a["cycle"]), "A": np.asarray(a["A"]),
                        "b": np.asarray(a["b"]), "c": np.asarray(a["c"]),
                        "n": np.asarray(a["n"]), "alarm": bool(a["alarm"]),
                        "chi2": float(a["chi2"]), "x": np.asarray(a["x"]),
                        "P": np.asarray(a["P"])}

    # ----------------------------------------------------------------------- processing

    def gap(self, k_resume: int) -> list[dict]:
        """Declare that the samples before ``k_resume`` are missing (a skipped block): the
        random walk widens P over them; the open cycle is closed if the gap passes it."""
        rows = []
        if self.k_next is None:
            return rows
        # from the last filtered sample to the first of the next data (whose window is padded
        # at the front with empty samples, which add their own Q)
        done = int(self.k_next) - (0 if self.left is None else len(self.left.k))
        n = int(k_resume) - int(k_resume) % self.config.window - done
        if n > 0:
            self.P = self.config.alpha ** (2 * n) * self.P + n * self.Q
        self.left = None
        self.k_next = int(k_resume)
        if self.acc is not None and self.acc["cycle"] < k_resume // self.config.samples_per_cycle:
            rows.append(self._close())
        return rows

    def process(self, data: TrackData) -> list[dict]:
        """Filter the samples of ``data`` (continuing the previous call exactly).

        Returns:
            The rows (dicts of :data:`ROW_COLUMNS`) of the cycles completed by this call.

        Raises:
            ValueError: ``data`` does not start at the next expected sample (name the
                indices), or its samples are not consecutive.
        """
        c = self.config
        k = np.asarray(data.k)
        if k.size == 0:
            return []
        if np.any(np.diff(k) != 1):
            raise ValueError("Tracker.process: samples are not consecutive (k must increase "
                             "by 1)")
        if self.k_next is not None and int(k[0]) != self.k_next:
            raise ValueError(f"Tracker.process: data starts at test sample {int(k[0])}, "
                             f"expected {self.k_next} (declare a gap first)")
        H = np.asarray(data.H) * self.scale
        # held coordinates: their (offline) contribution is known, their columns removed
        scaled = data._replace(H=H * self.free, y=np.asarray(data.y) - H @ self.u_held)
        if self.r is None:  # from the first cycle of data (the same whatever the blocks)
            first = TrackData(*(a[:c.samples_per_cycle] for a in scaled))
            self.r = self._noise_estimate(first)
        if self.left is not None:
            scaled = TrackData(*(np.concatenate([a, b]) for a, b in zip(self.left, scaled,
                                                                        strict=True)))
        elif int(scaled.k[0]) % c.window:  # the stream starts inside a window: pad it
            pad = int(scaled.k[0]) % c.window
            scaled = _pad_front(scaled, pad)
        self.k_next = int(k[-1]) + 1
        n_w = len(scaled.k) // c.window
        self.left = None
        if n_w * c.window < len(scaled.k):
            self.left = TrackData(*(a[n_w * c.window:] for a in scaled))
        rows = []
        for w0 in range(0, n_w, _CHUNK_WINDOWS):
            w1 = min(n_w, w0 + _CHUNK_WINDOWS)
            rows += self._windows(TrackData(*(a[w0 * c.window:w1 * c.window] for a in scaled)))
        return rows

    def finish(self) -> list[dict]:
        """Rows of the open cycle (if any) at the end of a stream (marked incomplete when
        the cycle has not been seen to its end). The state is left as it was, so a later
        resume appends the cycle again only through :meth:`process`, never duplicated by
        the caller that writes these rows only at the very end."""
        if self.acc is None:
            return []
        return [self._row(self.acc, complete=False)]

    # ----------------------------------------------------------------------- internals

    def _noise_estimate(self, d: TrackData) -> np.ndarray:
        # the same sums as _window_sums, in numpy (once per run: not worth compiling)
        w = np.asarray(d.mask, dtype=np.float64)
        H, y = np.asarray(d.H), np.asarray(d.y)
        A_s = np.einsum("nmp,nm,nmq->mpq", H, w, H)
        b_s = np.einsum("nmp,nm,nm->mp", H, w, y)
        c_s = np.einsum("nm,nm->m", w, y * y)
        n_s = w.sum(axis=0)
        _, _, _, r_hat = cycle_fit(A_s, b_s, c_s, n_s, np.ones(3),
                                   self.config.sensor_noise_std**2, self.free)
        if not np.all(np.isfinite(r_hat)):
            raise ValueError("Tracker: the first data do not determine the tracked "
                             "parameters (too few samples above the excitation gate); "
                             "give noise_std")
        return r_hat

    def _windows(self, d: TrackData) -> list[dict]:
        c = self.config
        W = c.window
        n_w = len(d.k) // W
        pad = _CHUNK_WINDOWS - n_w
        H = d.H.reshape(n_w, W, 3, _P)
        y = d.y.reshape(n_w, W, 3)
        m = d.mask.reshape(n_w, W, 3)
        valid = np.ones(n_w, bool)
        if pad:
            H = np.concatenate([H, np.zeros((pad, W, 3, _P))])
            y = np.concatenate([y, np.zeros((pad, W, 3))])
            m = np.concatenate([m, np.zeros((pad, W, 3), bool)])
            valid = np.concatenate([valid, np.zeros(pad, bool)])
        x, P, outs = _run_windows(self.x, self.P, H, y, m, valid, self.Q, self.r, c.alpha,
                                  c.alarm_chi2, self.reset, self.prior_var)
        xs, Ps, alarm, chi2, A_s, b_s, c_s, n_s = (np.asarray(o)[:n_w] for o in
                                                     jax.device_get(outs))
        self.x, self.P = np.asarray(x), np.asarray(P)
        rows = []
        spc = c.samples_per_cycle
        for j in range(n_w):
            cyc = int(d.k[j * W]) // spc
            if self.acc is not None and self.acc["cycle"] != cyc:
                rows.append(self._close())
            if self.acc is None:
                self.acc = {"cycle": cyc, "A": np.zeros((3, _P, _P)), "b": np.zeros((3, _P)),
                            "c": np.zeros(3), "n": np.zeros(3), "alarm": False, "chi2": 0.0}
            a = self.acc
            a["A"] = a["A"] + A_s[j]
            a["b"] = a["b"] + b_s[j]
            a["c"] = a["c"] + c_s[j]
            a["n"] = a["n"] + n_s[j]
            a["alarm"] = bool(a["alarm"] or alarm[j])
            a["chi2"] = float(max(a["chi2"], chi2[j]))
            a["x"], a["P"] = xs[j], Ps[j]
            if int(d.k[j * W]) + W >= (cyc + 1) * spc:  # the cycle's last window
                rows.append(self._close())
        return rows

    def _close(self) -> dict:
        row = self._row(self.acc, complete=bool(self.acc["n"].sum() > 0))
        self.acc = None
        return row

    def _row(self, a, complete) -> dict:
        c = self.config
        s = self.scale
        u, cov, crb, r_hat = cycle_fit(a["A"], a["b"], a["c"], a["n"], self.r,
                                       c.sensor_noise_std**2, self.free)
        u = u + self.u_held
        S = np.outer(s, s)
        theta, cov, crb = u * s, cov * S, crb * S
        kf_x, kf_P = a["x"] * s, a["P"] * S
        row = {"cycle": int(a["cycle"]),
               "t_start_s": a["cycle"] * c.samples_per_cycle / c.sample_rate_hz,
               "n_rows": int(a["n"].sum()), "complete": bool(complete),
               "alarm": bool(a["alarm"]), "chi2_max": float(a["chi2"])}
        for i, n in enumerate(_SHORT):
            row[n] = float(theta[i])
            row[f"{n}_std"] = float(math.sqrt(max(cov[i, i], 0.0)))
            row[f"{n}_crb"] = float(math.sqrt(max(crb[i, i], 0.0)))
        mu, mu_std = specimen_mu(theta[0], theta[1], cov[:2, :2], self.params)
        _, mu_crb = specimen_mu(theta[0], theta[1], crb[:2, :2], self.params)
        row.update(mu_h=float(mu), mu_h_std=float(mu_std), mu_h_crb=float(mu_crb))
        for i, n in enumerate(_SHORT):
            row[f"kf_{n}"] = float(kf_x[i])
            row[f"kf_{n}_std"] = float(math.sqrt(max(kf_P[i, i], 0.0)))
        kmu, kmu_std = specimen_mu(kf_x[0], kf_x[1], kf_P[:2, :2], self.params)
        row.update(kf_mu_h=float(kmu), kf_mu_h_std=float(kmu_std))
        for i in range(3):
            row[f"noise_std{i}"] = float(math.sqrt(r_hat[i]))
        return row


def _pad_front(d: TrackData, pad: int) -> TrackData:
    k = np.concatenate([np.arange(int(d.k[0]) - pad, int(d.k[0])), d.k])
    return TrackData(k=k, H=np.concatenate([np.zeros((pad, 3, _P)), d.H]),
                     y=np.concatenate([np.zeros((pad, 3)), d.y]),
                     mask=np.concatenate([np.zeros((pad, 3), bool), d.mask]),
                     theta_d=np.concatenate([np.zeros((pad, 3)), d.theta_d]),
                     load=np.concatenate([np.zeros(pad), d.load]))
