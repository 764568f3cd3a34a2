"""Output-error identification of the reversal friction through the closed loop.

Why. At a screw reversal the plant's Coulomb torque switches within one control period and
the acceleration jumps; the zero-phase filtered derivatives an inverse-model fit needs smear
the jump. On the default 20-cycle log, the inverse model evaluated with the *true*
parameters misses the measured torque by 35-250 mN m RMS (std) where a screw turns slower
than 10 rad/s, against 6-8 mN m of torque noise elsewhere (docs/identification.md, "Output
error at the reversals"). A fit of the low-velocity friction on those samples fits the
derivative error, not the friction. Output error needs no derivatives at the reversal: it
simulates the model.

What. The collection PD of the log (:func:`ctrl.rig.collect.collect_pd_step`, gains and
velocity filter from the sidecar's ``extra.collector``, delay from ``extra.plant``) is
replayed over the logged encoder angles and reference; this gives the controller's command
at every sample exactly, up to the encoder quantisation (no torque-sensor noise, no torque
gain error: the command is what the drive was told). Around each reversal a window of the
run is then simulated, the model under the same PD, reference and measured load, starting
from the logged state at the window's start (screw angles from the encoders, rates from the
filtered derivatives at a time when every screw is turning fast, where they are accurate),
and the simulated command is compared with the replayed one (multiple shooting: one short
rollout per window, all windows in one vmapped ``lax.scan``). The fitted parameters enter
through ``ctrl.rig.plant.plant_integrate``; the Jacobian is, by default, the central
differences of the jitted residual (:data:`JACOBIANS`: within 8e-7 of the exact one by
``jax.jacfwd`` straight through the scan, which stays as ``jacobian="exact"``, and without a
program of its own), and the Levenberg-Marquardt loop runs on the host around them
(:func:`_levenberg_marquardt`). Windows do not overlap, so their residuals
are independent, and the covariance is the cluster-robust (sandwich) one over windows: the
residual within a window is correlated (it is the closed loop's response to a model error
or to the load noise), which the plain Gauss-Newton covariance would ignore.

Why not optimistix here: its Gauss-Newton solvers linearise the residual with
``jax.linearize``, which stores every intermediate of the scans; one such Jacobian-vector
product took 8.2 s against 3.7 s for all eight columns by ``jacfwd`` on the default windows
(and 72 s against 30 s to compile).

Assumptions, stated: the drive applies the commanded torque (an actuator torque-constant
error scales every identified torque, the same common factor as the inverse model's); the
parameters not fitted here (inertias, eq. 16 load terms, Coulomb, viscous) come from the
inverse-model fit on the fast samples, where it is accurate; their covariance is propagated
into the intervals (:class:`Nuisance`), to first order.
"""

from __future__ import annotations

import functools
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ctrl.rig.collect import CollectState, collect_pd_step, collector_fields
from ctrl.rig.plant import PlantConfig, plant_integrate
from ident.core.aot import exported_jit
from ident.core.transfer import to_device
from ident.fit.codes import IdentCode
from ident.model.params import FIELD_DOCS, Params
from ident.model.transmission import screw_state, screw_states
from ident.workflow.signal import ident_data_from_log

__all__ = [
    "CollectorInfo",
    "collector_info",
    "OEStructure",
    "OE_STRUCTURES",
    "OEData",
    "parameter_value",
    "reversal_samples",
    "reversal_windows",
    "LogSignals",
    "replay_log",
    "replayed_torque_gain",
    "reference_rates",
    "windows_of",
    "oe_data_from_log",
    "rollout",
    "rollout_compiled",
    "warm_rollout",
    "SETTLE",
    "OEFit",
    "Nuisance",
    "fit_output_error",
    "warm_output_error",
    "DIVERGENCE_FACTOR",
    "IDENTIFIABLE_REL_STD",
]

DIVERGENCE_FACTOR = 50.0
"""A fit whose final cost exceeds this times its initial cost is reported as diverged."""

IDENTIFIABLE_REL_STD = 0.25
"""[1] Fisher test: a fitted parameter whose relative Cramer-Rao std (from the information of
the windows at the fitted residual level) exceeds this is "not identifiable from this log":
it is held at its start value and the fit is repeated without it."""

_PLANT_FIELDS = {"lugre_sigma0": ("N m/rad", (3,)), "lugre_sigma1": ("N m s/rad", (3,))}


class CollectorInfo(NamedTuple):
    """The collection PD of a log, as the sidecar records it.

    Attributes:
        kp: (3,) [N m/rad] proportional gains; kd: (3,) [N m s/rad] derivative gains.
        alpha: () [1] pole of the velocity filter; dt: () [s] control period.
        delay: [samples] command delay of the rig (``extra.plant.delay``).
        torque_limit: () [N m] saturation of the drives.
    """

    kp: np.ndarray
    kd: np.ndarray
    alpha: float
    dt: float
    delay: int
    torque_limit: float


def collector_info(meta: dict, source: str = "log") -> CollectorInfo:
    """The :class:`CollectorInfo` of a log's sidecar (``extra.collector`` and ``extra.plant``).

    Raises:
        ValueError: naming ``source`` and the key, when the sidecar does not say how the run
            was controlled (output error must replay the controller).
    """
    extra = meta.get("extra") if isinstance(meta, dict) else None
    col = (extra or {}).get("collector")
    if not isinstance(col, dict):
        raise ValueError(
            f"{source}: the sidecar has no 'extra.collector' (the collection PD's gains, "
            "velocity filter and period, as ctrl.rig.collect.collect_pd_info writes them); "
            "output-error identification replays that controller and cannot run without it")
    plant = (extra or {}).get("plant") or {}
    kp, kd, alpha, dt = collector_fields(col, f"{source}: sidecar 'extra.collector'")
    delay = plant.get("delay")
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
        raise ValueError(f"{source}: sidecar 'extra.plant.delay': expected the command delay "
                         f"in samples (an integer >= 0), got {delay!r}")
    limit = float(plant.get("torque_limit", math.inf))
    if not limit > 0:
        raise ValueError(f"{source}: sidecar 'extra.plant.torque_limit': expected > 0 N m, "
                         f"got {limit}")
    return CollectorInfo(kp=kp, kd=kd, alpha=alpha, dt=dt, delay=int(delay),
                         torque_limit=limit)


def _parse_entry(name: str):
    """'field' or 'field[i]' -> (field, index or None (all three), home 'params'|'plant')."""
    field, index = name, None
    if name.endswith("]") and "[" in name:
        field, rest = name[:-1].split("[", 1)
        index = int(rest)
    if field in _PLANT_FIELDS:
        shape, home = _PLANT_FIELDS[field][1], "plant"
    elif field in FIELD_DOCS:
        shape, home = FIELD_DOCS[field][1], "params"
    else:
        raise ValueError(f"OEStructure.fitted: unknown parameter {name!r}: {field!r} is neither "
                         "a field of ident.model.params.Params nor lugre_sigma0 / "
                         "lugre_sigma1")
    if index is not None and not (shape and 0 <= index < shape[0]):
        raise ValueError(f"OEStructure.fitted: index of {name!r} out of range for shape "
                         f"{shape}")
    return field, index, home


@dataclass(frozen=True)
class OEStructure:
    """A friction structure fitted by output error (static, hashable).

    Attributes:
        name: the structure's name.
        friction_law: the simulated model's law: ``"smooth"`` (the Params torque of
            ``ident.model.dynamics`` with its smooth-sign widths and Stribeck term) or
            ``"lugre"`` (LuGre bristle dynamics at the screws, ``ctrl.rig.plant``).
        fitted: parameter names: ``"field[i]"`` for one element of a (3,) field, ``"field"``
            for a scalar field or for one value shared by the three screws; fields of
            :class:`~ident.model.params.Params` or ``lugre_sigma0`` / ``lugre_sigma1``.
        substeps: RK4 sub-steps per control period of the model (the smooth model with a
            0.25 rad/s width is stiff near rest: 6 keep RK4 stable, docs/true-rig.md).
    """

    name: str
    friction_law: str
    fitted: tuple[str, ...]
    substeps: int = 6

    def __post_init__(self):
        if self.friction_law not in ("smooth", "lugre"):
            raise ValueError(f"OEStructure.friction_law: expected 'smooth' or 'lugre', got "
                             f"{self.friction_law!r}")
        if not self.fitted or len(set(self.fitted)) != len(self.fitted):
            raise ValueError(f"OEStructure.fitted: expected distinct names, got {self.fitted}")
        for n in self.fitted:
            _parse_entry(n)
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"OEStructure.substeps: expected an integer >= 1, got "
                             f"{self.substeps!r}")

    def without(self, names) -> OEStructure:
        """The structure with ``names`` no longer fitted."""
        return OEStructure(self.name, self.friction_law,
                           tuple(n for n in self.fitted if n not in set(names)), self.substeps)


_STRIBECK = tuple(f"screw_stribeck[{i}]" for i in range(3))
OE_STRUCTURES = {
    "stribeck": OEStructure("stribeck", "smooth", _STRIBECK + (
        "screw_stribeck_velocity", "screw_width")),
    "lugre": OEStructure("lugre", "lugre", _STRIBECK + (
        "screw_stribeck_velocity", "lugre_sigma0", "lugre_sigma1")),
}
"""The named structures: ``stribeck`` (static: the Stribeck excess per screw, one Stribeck
velocity and one smooth-sign width) and ``lugre`` (dynamic: the same Stribeck excess and
velocity, one bristle stiffness sigma0 and damping sigma1 shared by the screws). The Coulomb
and viscous levels are those of the inverse model, which the fast samples determine: refitted
here (``screw_coulomb[i]`` may be added to a structure) they moved by 3-4 times the std the
reversal windows state, a sign that the windows' information about them is overstated
(3-seed trial, docs/identification.md)."""


def _get(params: Params, plant: PlantConfig, name):
    field, index, home = _parse_entry(name)
    src = params if home == "params" else plant
    v = jnp.asarray(getattr(src, field), dtype=jnp.float64)
    return v[index] if index is not None else (v[0] if v.ndim else v)


def parameter_value(params: Params, plant: PlantConfig, name: str) -> float:
    """The value of an output-error parameter name (:class:`OEStructure`) in the model
    (read on the host: no program is compiled for it)."""
    field, index, home = _parse_entry(name)
    v = np.asarray(getattr(params if home == "params" else plant, field), dtype=np.float64)
    return float(v[index] if index is not None else (v.flat[0] if v.ndim else v))


def _set(params: Params, plant: PlantConfig, names, values):
    """(params, plant) with the named entries set to ``values`` (traceable)."""
    changes: dict[str, dict] = {"params": {}, "plant": {}}
    for n, v in zip(names, values, strict=True):
        field, index, home = _parse_entry(n)
        src = params if home == "params" else plant
        cur = changes[home].get(field, jnp.asarray(getattr(src, field), dtype=jnp.float64))
        if cur.ndim == 0:
            cur = v
        elif index is None:
            cur = jnp.full(cur.shape, v)
        else:
            cur = cur.at[index].set(v)
        changes[home][field] = cur
    params = params.replace(**changes["params"]) if changes["params"] else params
    plant = plant.replace(**changes["plant"]) if changes["plant"] else plant
    return params, plant.replace(params=params)


class OEData(NamedTuple):
    """The windows of one log, as arrays (a pytree; M windows of W samples).

    Attributes:
        start: (M,) int, log index of each window's first sample.
        q0, qd0: (M, 3) [rad, rad/s] gait state at the window start.
        theta_prev, vel: (M, 3) [rad, rad/s] collection-PD state before the start sample.
        pending: (M, d, 3) [N m] commands issued before the start and applied in the window.
        th_ref, thd_ref: (M, W, 3) [rad, rad/s] reference screw angles and rates.
        load: (M, W) [N] measured axial load (the model's input, held over each period).
        u: (M, W, 3) [N m] the replayed PD command (the output compared with the model's).
        mask: (M, W) 1.0 where the sample counts in the residual, 0.0 in the padding.
        sqrt_w: (3,) [1/(N m)] per-screw residual weights.
    """

    start: jax.Array
    q0: jax.Array
    qd0: jax.Array
    theta_prev: jax.Array
    vel: jax.Array
    pending: jax.Array
    th_ref: jax.Array
    thd_ref: jax.Array
    load: jax.Array
    u: jax.Array
    mask: jax.Array
    sqrt_w: jax.Array

    @property
    def n_windows(self) -> int:
        """Windows that count (the padding windows have an all-zero mask)."""
        return int(np.sum(np.any(np.asarray(self.mask) > 0, axis=1)))

    @property
    def n_rows(self) -> int:
        """Residual rows that count (3 per unmasked sample)."""
        return int(3 * np.sum(np.asarray(self.mask)))


def reversal_samples(speed) -> np.ndarray:
    """Sample indices k where a screw's speed (N,) changes sign between k - 1 and k."""
    s = np.signbit(np.asarray(speed))
    return np.nonzero(s[1:] != s[:-1])[0] + 1


def reversal_windows(screw_speed, fs: float, pre_s: float = 0.02,
                     post_s: float | None = None, edge_speed: float = 15.0):
    """Non-overlapping windows, one around each screw reversal (overlapping ones merged).

    A reversal of screw i is a sign change of its (filtered) speed. Its window runs from
    ``pre_s`` before to ``post_s`` after; windows that overlap are merged into one, and
    each start is moved back (by at most ``pre_s``) to the last sample where every screw
    turns faster than ``edge_speed``, so that the rollout starts from an accurately known
    state.

    Args:
        screw_speed: (N, 3) [rad/s] filtered screw rates of the log.
        fs: [Hz] sample rate.
        pre_s, post_s: [s] window extent before / after a reversal (> 0); ``post_s`` None:
            the longest time any reversal of the log spends below ``edge_speed`` after its
            sign change, plus 10 ms, and at least 50 ms.
        edge_speed: [rad/s] speed every screw should exceed at a window's start.

    Returns:
        (starts (M,) int, lengths (M,) int), in samples.

    Raises:
        ValueError: a window shorter than the reversal (``post_s`` ends before the reversing
            screw is back above ``edge_speed``), or no reversal in the log.
    """
    v = np.asarray(screw_speed, dtype=np.float64)
    pre = int(round(pre_s * fs))
    if post_s is None:
        dwell = [0]
        for i in range(3):
            for k in reversal_samples(v[:, i]):
                fast = np.nonzero(np.abs(v[k:, i]) >= edge_speed)[0]
                if fast.size:
                    dwell.append(int(fast[0]))
        post_s = max(0.05, (max(dwell) + round(0.01 * fs)) / fs)
    post = int(round(post_s * fs))
    if pre < 1 or post < 1:
        raise ValueError(f"reversal_windows: pre_s and post_s must span at least one sample, "
                         f"got {pre_s} s, {post_s} s at {fs} Hz")
    events = []
    for i in range(3):
        for k in reversal_samples(v[:, i]):
            if pre + SETTLE <= k < len(v) - post:
                events.append((int(k), i))
    if not events:
        raise ValueError("reversal_windows: no screw reversal far enough from the log's ends")
    events.sort()
    for k, i in events:
        fast = np.nonzero(np.abs(v[k:, i]) >= edge_speed)[0]
        back = fast[0] if fast.size else len(v)
        if back > post:
            raise ValueError(
                f"reversal_windows: the window ({post_s * 1e3:.0f} ms after the reversal) is "
                f"shorter than the reversal of screw {i + 1} at sample {k}: it stays below "
                f"{edge_speed:g} rad/s for {back / fs * 1e3:.0f} ms; lengthen post_s")
    spans = []
    for k, _i in events:
        a, b = k - pre, k + post
        if spans and a <= spans[-1][1]:
            spans[-1][1] = max(spans[-1][1], b)
        else:
            spans.append([a, b])
    starts, lengths = [], []
    lo = SETTLE
    for a, b in spans:
        allfast = np.all(np.abs(v[max(lo, a - pre):a + 1]) >= edge_speed, axis=1)
        idx = np.nonzero(allfast)[0]
        a2 = max(lo, a - pre) + int(idx[-1]) if idx.size else a
        a2 = max(a2, lo)
        starts.append(a2)
        lengths.append(b - a2)
        lo = b
    return np.asarray(starts, dtype=np.int64), np.asarray(lengths, dtype=np.int64)


@exported_jit
def _replay(kp, kd, alpha, dt, theta, th_ref, thd_ref):
    """The collection PD over a logged run: commands u (N, 3) and the PD state before each
    sample, (theta_prev (N, 3), vel (N, 3))."""
    init = CollectState(theta_prev=theta[0], vel=thd_ref[0])

    def step(s, x):
        th, tr, tdr = x
        u, s1 = collect_pd_step(kp, kd, alpha, dt, s, th, tr, tdr)
        return s1, (u, s.theta_prev, s.vel)

    _, (u, tp, vel) = lax.scan(step, init, (theta, th_ref, thd_ref))
    return u, tp, vel


class LogSignals(NamedTuple):
    """A log replayed through its collection PD, sample by sample (host arrays, N samples).

    Attributes:
        u: (N, 3) [N m] the PD command issued at each sample (saturated).
        theta_prev, vel: (N, 3) [rad, rad/s] the PD state before each sample.
        th_ref, thd_ref: (N, 3) [rad, rad/s] reference screw angles and rates.
        q, qd: (N, 3) [rad, rad/s] filtered gait state at each sample (not moved to the
            period midpoints).
        screw_speed: (N, 3) [rad/s] filtered screw rates.
        load: (N,) [N] measured load; tau: (N, 3) [N m] measured torque.
        delay: [samples] command delay; fs: [Hz] sample rate.
        replay_std: (3,) [N m] std of tau[k + d] - u[k] (the torque noise when the replay
            is right); replay_gain: (3,) [1] least-squares gain of tau[k + d] on u[k] (the
            torque measurement's gain 1 + g_i, if the drive applies the command exactly).
    """

    u: np.ndarray
    theta_prev: np.ndarray
    vel: np.ndarray
    th_ref: np.ndarray
    thd_ref: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    screw_speed: np.ndarray
    load: np.ndarray
    tau: np.ndarray
    delay: int
    fs: float
    replay_std: np.ndarray
    replay_gain: np.ndarray


SETTLE = 20
"""[samples] the PD replay's velocity filter starts from a guess at the log's first sample;
after 20 samples its error has decayed by alpha^20 (< 1e-10 at the default 200 Hz filter),
so no window starts earlier."""


def reference_rates(log, source: str = "log"):
    """(ref_qd (N, 3) [rad/s], how) of a log's reference gait angles.

    The reference's rates are not logged. When the sidecar names a built-in profile whose
    angles at the log's times equal the logged reference (to 1e-9 rad), its exact rates are
    used ("profile"); otherwise sixth-order central differences of the logged reference
    ("differences"). Second-order differences were not enough: their error (h^2 / 6 times
    the third derivative), through the PD's derivative term, drove the model differently
    from the rig and biased the Stribeck estimates by 0.13-0.17 % with ideal sensors; with
    the exact rates the same fit is within 0.012 %.
    """
    from ident.model.profiles import BUILTIN_PROFILES, builtin_profile

    ref_q = np.asarray(log.ref_q, dtype=np.float64)
    prof = (log.meta or {}).get("profile") or {}
    name, period = prof.get("name"), prof.get("period_s")
    if name in BUILTIN_PROFILES and isinstance(period, int | float) and period > 0:
        p = builtin_profile(name, period=float(period))
        q, qd, _ = (np.asarray(a) for a in p.angles(np.asarray(log.t, dtype=np.float64)))
        if np.max(np.abs(q - ref_q)) <= 1e-9:
            return qd, "profile"
    h = 1.0 / float(log.sample_rate)
    c = np.array([-1.0, 9.0, -45.0, 0.0, 45.0, -9.0, 1.0]) / (60.0 * h)
    n = ref_q.shape[0]
    if n < 7:
        raise ValueError(f"{source}: {n} samples: too few for the reference rates")
    qd = np.empty_like(ref_q)
    qd[3:n - 3] = sum(c[j] * ref_q[j:n - 6 + j] for j in range(7))
    qd[:3] = np.gradient(ref_q[:6], h, axis=0, edge_order=2)[:3]
    qd[n - 3:] = np.gradient(ref_q[n - 6:], h, axis=0, edge_order=2)[3:]
    return qd, "differences"


def replay_log(log, params: Params, info: CollectorInfo, *, cutoff_hz: float = 200.0,
               source: str = "log") -> LogSignals:
    """Replay the collection PD over a log and check it reproduces the logged torques.

    The reference screw rates come from :func:`reference_rates`.

    Raises:
        ValueError: the collector's period is not the log's; its replay misses the logged
            torques by more than 10 % of their RMS (wrong gains, filter, delay or sign).
    """
    fs = float(log.sample_rate)
    if not math.isclose(1.0 / fs, info.dt, rel_tol=1e-6):
        raise ValueError(f"{source}: the collector's period {info.dt} s differs from the log's "
                         f"sample period {1.0 / fs} s")
    n = log.n_samples
    d = info.delay
    if n < 2 * SETTLE + d + 2:
        raise ValueError(f"{source}: {n} samples; output error needs at least "
                         f"{2 * SETTLE + d + 2}")
    theta = np.asarray(log.theta, dtype=np.float64)
    ref_q = np.asarray(log.ref_q, dtype=np.float64)
    ref_qd, _how = reference_rates(log, source)
    th_ref, thd_ref = screw_states(params, ref_q, ref_qd)
    u, tp, vel = _replay(jnp.asarray(info.kp), jnp.asarray(info.kd), info.alpha, info.dt,
                         jnp.asarray(theta), th_ref, thd_ref)
    u = np.clip(np.asarray(u), -info.torque_limit, info.torque_limit)
    tau = np.asarray(log.tau, dtype=np.float64)
    tm, um = tau[SETTLE + d:], u[SETTLE:n - d]
    gain = np.sum(tm * um, axis=0) / np.sum(um * um, axis=0)
    res = tm - gain * um
    rstd = res.std(axis=0)
    trms = np.sqrt(np.mean(tm**2, axis=0))
    if np.any(rstd > 0.1 * trms) or np.any(np.abs(gain - 1.0) > 0.2):
        raise ValueError(
            f"{source}: the sidecar's collection PD does not reproduce the logged torques: "
            f"its replay (delay {d}) misses them by {np.round(rstd, 4).tolist()} N m RMS per "
            f"motor (torques {np.round(trms, 3).tolist()} N m RMS) with gains "
            f"{np.round(gain, 3).tolist()}; the gains, filter, delay or torque sign in "
            "'extra.collector'/'extra.plant' are not those of the run")
    d_log = ident_data_from_log(log, params, "butter", cutoff_hz, trim_s=0.0,
                                torque_timing="instant", load_timing="instant")
    _, sp = screw_states(params, d_log.q, d_log.qd)
    return LogSignals(u=u, theta_prev=np.asarray(tp), vel=np.asarray(vel),
                      th_ref=np.asarray(th_ref), thd_ref=np.asarray(thd_ref),
                      q=np.asarray(d_log.q), qd=np.asarray(d_log.qd),
                      screw_speed=np.asarray(sp), load=np.asarray(log.load, dtype=np.float64),
                      tau=tau, delay=d, fs=fs, replay_std=rstd, replay_gain=gain)


WINDOW_QUANTUM = 25
"""[samples] window lengths are padded up to a multiple of this (masked)."""
COUNT_QUANTUM = 8
"""Window counts are padded up to a multiple of this (windows with an all-zero mask)."""


def replayed_torque_gain(log, params: Params, source: str = "log") -> np.ndarray:
    """(3,) [1] a log's torque gains per motor: the collection PD recorded in its sidecar,
    replayed against its torques (:func:`replay_log`'s ``replay_gain``; what ``hipsim track
    --torque-gain auto`` divides the torques by).

    Raises:
        ValueError: as :func:`collector_info` and :func:`replay_log`, naming ``source``.
    """
    sig = replay_log(log, params, collector_info(log.meta, source), source=source)
    return np.asarray(sig.replay_gain)


def windows_of(sig: LogSignals, starts, lengths, pad: bool = True) -> OEData:
    """The :class:`OEData` of windows (starts (M,), lengths (M,) samples) of a replayed log,
    padded to the longest (weights one); ``pad``: round the shapes up (below)."""
    starts = np.asarray(starts, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    n = sig.u.shape[0]
    d = sig.delay
    if np.any(starts < SETTLE) or np.any(starts + lengths > n) or np.any(lengths < 1):
        raise ValueError(f"windows_of: windows must lie in samples {SETTLE}..{n} with a "
                         "positive length")
    # shapes rounded up (W to 25 samples, M to 8 windows; the padding is masked), so that
    # logs of similar length share one compiled rollout and Jacobian
    wq, mq = (WINDOW_QUANTUM, COUNT_QUANTUM) if pad else (1, 1)
    W = -(-int(lengths.max()) // wq) * wq
    m_real = len(starts)
    m_pad = -(-m_real // mq) * mq
    starts = np.concatenate([starts, np.full(m_pad - m_real, starts[0])])
    lengths = np.concatenate([lengths, np.zeros(m_pad - m_real, dtype=np.int64)])
    idx = np.minimum(starts[:, None] + np.arange(W)[None, :], n - 1)
    mask = np.arange(W)[None, :] < lengths[:, None]
    pend = (np.stack([sig.u[starts - d + j] for j in range(d)], axis=1) if d
            else np.zeros((len(starts), 0, 3)))
    return OEData(
        start=to_device(starts), q0=to_device(sig.q[starts]),
        qd0=to_device(sig.qd[starts]), theta_prev=to_device(sig.theta_prev[starts]),
        vel=to_device(sig.vel[starts]), pending=to_device(pend),
        th_ref=to_device(sig.th_ref[idx]), thd_ref=to_device(sig.thd_ref[idx]),
        load=to_device(sig.load[idx]), u=to_device(sig.u[idx]),
        mask=to_device(mask, np.float64), sqrt_w=to_device(np.ones(3)))


def oe_data_from_log(log, params: Params, info: CollectorInfo, *, cutoff_hz: float = 200.0,
                     pre_s: float = 0.02, post_s: float | None = None,
                     edge_speed: float = 15.0, source: str = "log"):
    """The reversal windows of a log as :class:`OEData`, and its :class:`LogSignals`.

    Args:
        log: :class:`ident.logs.runlog.RunLog` with reference columns.
        params: model parameters (geometry for the kinematics).
        info: the log's collection PD (:func:`collector_info`).
        cutoff_hz: [Hz] derivative cutoff for the windows' initial rates.
        pre_s, post_s, edge_speed: window placement (:func:`reversal_windows`).
        source: how errors name the log.

    Returns:
        ``(data, signals)``.

    Raises:
        ValueError: see :func:`replay_log` and :func:`reversal_windows`.
    """
    sig = replay_log(log, params, info, cutoff_hz=cutoff_hz, source=source)
    starts, lengths = reversal_windows(sig.screw_speed, sig.fs, pre_s, post_s, edge_speed)
    return windows_of(sig, starts, lengths), sig


def _lugre_z0(plant: PlantConfig, params: Params, thd0):
    """Steady-state bristle deflection (3,) [rad] at screw speed thd0 (3,) [rad/s]."""
    fc = params.screw_coulomb
    g = fc + params.screw_stribeck * jnp.exp(-((thd0 / params.screw_stribeck_velocity) ** 2))
    return jnp.sign(thd0) * g / plant.lugre_sigma0


def rollout(struct: OEStructure, params: Params, plant: PlantConfig, info: CollectorInfo,
            data: OEData):
    """The model's PD command (M, W, 3) [N m] in every window (vmapped ``lax.scan``).

    Each window starts from (q0, qd0) with the PD state and pending commands of the log; at
    every sample the model's encoder angle goes into :func:`collect_pd_step` unquantised
    (quantising it would make the output piecewise constant in the parameters), the pending
    command is applied over the period with the measured load, and the command issued is the
    output. The rig's PD saw quantised angles: that command noise (about 1.4 mN m through the
    derivative term) drives the rig but not the model, and dominates the command residual at
    the true parameters (0.55-0.62 mN m RMS; 0.12-0.16 mN m with unquantised encoders).
    Adding the log's quantisation error estimated as logged minus smoothed angle made it
    worse (0.7-1.1 mN m: near the reversals the smoothing's own error exceeds a count).
    """
    kp, kd = jnp.asarray(info.kp), jnp.asarray(info.kd)
    dt = info.dt
    lugre = struct.friction_law == "lugre"
    # an exact zero that depends on the fitted values (positive and finite), added to each
    # window's start state: forward mode then finds every carry of the scan depending on
    # them from the first step and transforms the loop body once, instead of once per round
    # of its fixpoint (the Jacobian's tracing 2.1 -> 1.4 s on the default windows, values
    # identical bit for bit)
    dep = 0.0 * sum(_get(params, plant, n) for n in struct.fitted)

    def window(q0, qd0, tp, vel, pending, th_ref, thd_ref, load):
        th0, thd0 = screw_state(params, q0, qd0)
        z0 = _lugre_z0(plant, params, thd0) if lugre else jnp.zeros(3)

        def step(c, x):
            q, qd, z, cs, pend = c
            tr, tdr, f = x
            th, _ = screw_state(params, q)
            u, cs1 = collect_pd_step(kp, kd, info.alpha, dt, cs, th, tr, tdr)
            u = jnp.clip(u, -info.torque_limit, info.torque_limit)
            if pend.shape[0]:
                tau, pend1 = pend[0], jnp.concatenate([pend[1:], u[None]], axis=0)
            else:
                tau, pend1 = u, pend
            q1, qd1, z1, _ = plant_integrate(plant, q, qd, z, tau, f, dt, struct.substeps,
                                             dep)
            return (q1, qd1, z1, cs1, pend1), u

        init = (q0, qd0, z0, CollectState(theta_prev=tp, vel=vel), pending)
        init = jax.tree.map(lambda v: v + dep, init)
        _, u = lax.scan(step, init, (th_ref, thd_ref, load))
        return u

    return jax.vmap(window)(data.q0, data.qd0, data.theta_prev, data.vel, data.pending,
                            data.th_ref, data.thd_ref, data.load)


class _Args(NamedTuple):
    params: Params
    plant: PlantConfig
    data: OEData
    scale: jax.Array
    prior_mean: jax.Array
    prior_isd: jax.Array


def _residual(struct: OEStructure, info: CollectorInfo, u, a: _Args):
    """Weighted residuals: (M W 3,) data rows (zero in the padding), then prior rows."""
    vals = a.scale * jnp.exp(u)
    params, plant = _set(a.params, a.plant, struct.fitted, vals)
    sim = rollout(struct, params, plant, info, a.data)
    r = ((sim - a.data.u) * a.data.sqrt_w * a.data.mask[..., None]).reshape(-1)
    return jnp.concatenate([r, (vals - a.prior_mean) * a.prior_isd])


_INFO: dict = {}


def _info_key(info: CollectorInfo):
    """A hashable key for ``info`` (a static argument of the jitted residuals)."""
    key = (tuple(np.asarray(info.kp).tolist()), tuple(np.asarray(info.kd).tolist()),
           float(info.alpha), float(info.dt), int(info.delay), float(info.torque_limit))
    _INFO[key] = info
    return key


_JAXPRS: dict = {}
_JAXPRS_LOCK = threading.Lock()
_JAXPRS_KEPT = 16


def _residual_jaxpr(struct, info_key, u, a):
    """The residual's jaxpr for the shapes and dtypes of ``(u, a)`` (concrete arrays or the
    tracers of an enclosing trace), traced once per process: the residual's program, its
    Jacobian's and the forward differences' all evaluate this one jaxpr, so the rollout's
    Python code is traced once rather than once per program (a cold first fit traced it
    0.44 s for the residual and 1.07 s for the Jacobian; the Jacobian's trace of the jaxpr
    takes 0.21 s, and the lowered programs are the same text). Threads that ask for the same
    jaxpr wait for the first to trace it; the last :data:`_JAXPRS_KEPT` are kept."""
    leaves, tree = jax.tree.flatten((u, a))
    avals = tuple(jax.typeof(x) for x in leaves)
    key = (struct, info_key, tree, tuple((v.shape, v.dtype, v.weak_type) for v in avals))
    with _JAXPRS_LOCK:
        got = _JAXPRS.get(key)
        if got is None:
            specs = [jax.ShapeDtypeStruct(v.shape, v.dtype, weak_type=v.weak_type)
                     for v in avals]
            got = jax.make_jaxpr(lambda *lv: _residual(
                struct, _INFO[info_key], *jax.tree.unflatten(tree, lv)))(*specs)
            while len(_JAXPRS) >= _JAXPRS_KEPT:
                del _JAXPRS[next(iter(_JAXPRS))]
            _JAXPRS[key] = got
    return got


def _residual_shared(struct, info_key, u, a):
    """:func:`_residual` (with ``info = _INFO[info_key]``) through :func:`_residual_jaxpr`."""
    from jax.extend.core import jaxpr_as_fun

    return jaxpr_as_fun(_residual_jaxpr(struct, info_key, u, a))(*jax.tree.leaves((u, a)))[0]


@exported_jit(static_argnames=("struct", "info_key"))
def _res(struct, info_key, u, a):
    return _residual_shared(struct, info_key, u, a)


@exported_jit(static_argnames=("struct", "info_key"))
def _res_jac_exact(struct, info_key, u, a):
    """Residual (R,) and its exact Jacobian (R, K): forward mode straight through the scan
    (``jax.jacfwd``: the K tangents travel with the rollout). ``jax.linearize``, which
    optimistix's Gauss-Newton solvers use, stores every intermediate of the scans and took
    2.2x longer for one column than this for eight on the default windows."""

    def with_value(v):
        r = _residual_shared(struct, info_key, v, a)
        return r, r

    J, r = jax.jacfwd(with_value, has_aux=True)(u)
    return r, J


JACOBIANS = ("central", "exact", "fd")
"""The output error's Jacobians. ``"central"`` (the default) evaluates the residual's own
compiled program 2 K times per Jacobian, a few at a time, and needs no program of its own:
the exact forward-mode Jacobian's program took 3.2 s of tracing and 7-9 CPU-s of compiling
in a cold ``hipsim identify``, its central differences agree with it to 8e-7 of each
column's norm (:data:`CENTRAL_STEP`), and on the default windows they take about as long
per Jacobian. ``"exact"`` is the tests' truth; ``"fd"`` the benchmark's forward
differences."""

FD_STEP = 1e-6
"""Forward-difference step in the log variables (a relative step of 1e-6 in each value)."""


@exported_jit(static_argnames=("struct", "info_key"))
def _res_jac_fd(struct, info_key, u, a):
    """Residual and a forward-difference Jacobian (the MuJoCo sysid / BIRDy way): K + 1
    rollouts, vmapped."""
    pts = jnp.concatenate([u[None], u[None] + FD_STEP * jnp.eye(u.shape[0])], axis=0)
    rs = jax.vmap(lambda v: _residual_shared(struct, info_key, v, a))(pts)
    return rs[0], ((rs[1:] - rs[0]) / FD_STEP).T


CENTRAL_STEP = 1e-3
"""Central-difference step of the default Jacobian (``jacobian="central"``), in the log
variables (a relative step of 1e-3 in each value). The residual of a closed-loop rollout
carries rounding noise of about 8e-10 of a column's norm, so the columns' error is that
noise over the step plus the step's truncation (of order step^2): measured against the
exact forward-mode Jacobian on the 5-cycle default log, 2.4e-7-7.9e-7 of each column's norm
at 1e-3, 7.7e-6 at 1e-4 and 7.7e-5 at 1e-5 (noise) and 6.9e-6 at 3e-3 (truncation)."""


@functools.lru_cache(maxsize=1)
def _eval_pool() -> ThreadPoolExecutor:
    """The worker threads that evaluate the compiled residual at several points at once (the
    central differences and the nuisance Jacobian) and a Jacobian's window parts (one pool
    per process, made on use)."""
    return ThreadPoolExecutor(min(4, os.cpu_count() or 1), thread_name_prefix="hipsim-res")


def _residuals_at(res, points) -> list[np.ndarray]:
    """``res(x)`` as numpy arrays for every ``x`` in ``points``, a few at a time: the points
    are independent and each evaluation alone hands its small kernels between XLA's threads,
    so two or more at once keep both cores busy (the same program and inputs, so the same
    bits: 28 residuals of the default windows took 0.70-0.76 s one after another and
    0.44-0.46 s a few at a time)."""
    return list(_eval_pool().map(lambda x: np.asarray(res(x)), points))


def _res_jac_central(struct, info_key, u, a: _Args, free, r_at_u=None):
    """Residual (R,) at ``u`` (K,) and its Jacobian (R, len(free)) along the coordinates
    ``free``: the data rows by central differences of the compiled residual
    (:data:`CENTRAL_STEP`; 2 len(free) evaluations, :func:`_residuals_at`), the prior rows
    exactly ((value - mean) / std with value = scale exp(u)). ``r_at_u``: the residual at
    ``u`` where the caller has it (else it is evaluated with the others)."""
    u = np.asarray(u, dtype=np.float64)
    free = np.asarray(free)
    r, J = _central_differences(lambda x: _res(struct, info_key, jnp.asarray(x), a), u, free,
                                r_at_u)
    n_prior = int(np.shape(a.scale)[0])
    J[-n_prior:] = 0.0
    J[J.shape[0] - n_prior + free, np.arange(len(free))] = (
        np.asarray(a.scale)[free] * np.exp(u[free]) * np.asarray(a.prior_isd)[free])
    return r, J


def _central_differences(res, u, free, r_at_u=None):
    """``(r, J)`` at ``u`` (K,): ``r = res(u)`` (or ``r_at_u``) and the central differences
    (R, len(free)) of ``res`` along the coordinates ``free``, with :data:`CENTRAL_STEP`."""
    pts = []
    for k in free:
        for sgn in (1.0, -1.0):
            x = u.copy()
            x[k] += sgn * CENTRAL_STEP
            pts.append(x)
    if r_at_u is None:
        pts.append(u)
    rs = _residuals_at(res, pts)
    r = rs[-1] if r_at_u is None else np.asarray(r_at_u)
    J = np.stack([(rs[2 * j] - rs[2 * j + 1]) / (2.0 * CENTRAL_STEP)
                  for j in range(len(free))], axis=1)
    return r, J


JACOBIAN_PARTS = 2
"""The Jacobian is evaluated on the windows in this many equal parts at once, one thread
each (on a machine with at least that many cores): the same program on each part and the
same bits as on all windows (each window's rows depend on that window alone), but two
evaluations side by side keep XLA's two threads each on its own work, where one evaluation
hands every time step's small kernels between them: the default pipeline's 72 windows took
257-280 ms in two parts of 36 against 328-520 ms whole (three or four parts: 328-436 ms;
the residual alone, about a tenth of the work, is faster whole: 39-43 against 58-70 ms)."""

def _jacobian_parts() -> int:
    return JACOBIAN_PARTS if (os.cpu_count() or 1) >= JACOBIAN_PARTS else 1


def _window_parts(a: _Args, n: int) -> list[_Args]:
    """``a`` with its windows cut into ``n`` equal consecutive parts (sliced on the host: a
    device slice would compile a program per field), or ``[a]`` where they do not divide."""
    d = a.data
    m = int(np.shape(d.mask)[0])
    if n <= 1 or m % n:
        return [a]

    def cut(lo, hi):
        return d._replace(**{f: to_device(np.asarray(getattr(d, f))[lo:hi])
                             for f in d._fields if f != "sqrt_w"})

    return [a._replace(data=cut(i * m // n, (i + 1) * m // n)) for i in range(n)]


def _res_jac_parts(rj, struct, key, u, parts: list[_Args], n_data: int):
    """(r, J) on all windows from ``rj`` on their parts (:func:`_window_parts`), evaluated
    at once: the parts' data rows in order, then the prior rows (the same in every part)."""
    if len(parts) == 1:
        r, J = rj(struct, key, u, parts[0])
        return np.asarray(r), np.asarray(J)
    # (the residuals' pool: it has at least JACOBIAN_PARTS threads where parts are used)
    outs = list(_eval_pool().map(
        lambda p: tuple(np.asarray(x) for x in rj(struct, key, u, p)), parts))
    h = n_data // len(parts)
    r = np.concatenate([o[0][:h] for o in outs] + [outs[0][0][h:]])
    J = np.concatenate([o[1][:h] for o in outs] + [outs[0][1][h:]], axis=0)
    return r, J


def _levenberg_marquardt(res, res_jac, u0, max_steps, xtol, ftol):
    """Levenberg-Marquardt with Marquardt's diagonal scaling and Nielsen's damping rule
    (Madsen, Nielsen, Tingleff 2004, "Methods for non-linear least squares problems",
    alg. 3.16), on the host around the jitted residual and Jacobian.

    Stops when a step changes every variable by less than ``xtol`` (relative, plus xtol
    absolute: the variables are logs) or an accepted step lowers the cost by less than
    ``ftol`` of it.

    Returns:
        (u, converged, jacobians, cost0, cost, r, J) with cost = |r|^2 and r, J at u;
        jacobians counts the Jacobian evaluations (the iterations that were accepted).
    """
    u = np.asarray(u0, dtype=np.float64)
    r, J = (np.asarray(x) for x in res_jac(u))
    cost0 = cost = float(r @ r)
    if not math.isfinite(cost0):
        return u, False, 1, cost0, cost0, r, J
    A, g = J.T @ J, J.T @ r
    D = np.maximum(np.diag(A), 1e-300)
    mu, nu = 1e-3, 2.0
    n_jac, trials, converged = 1, 0, False
    while n_jac <= max_steps and trials < 4 * max_steps:
        trials += 1
        h = np.linalg.solve(A + mu * np.diag(D), -g)
        if np.all(np.abs(h) <= xtol * (np.abs(u) + xtol)):
            converged = True
            break
        u_new = u + h
        r_new = np.asarray(res(u_new))
        cost_new = float(r_new @ r_new) if np.all(np.isfinite(r_new)) else math.inf
        pred = float(h @ (mu * D * h - g))  # twice the predicted reduction of cost / 2
        rho = (cost - cost_new) / pred if pred > 0 else -1.0
        if rho > 0:
            small = cost - cost_new <= ftol * cost
            u = u_new
            r, J = (np.asarray(x) for x in res_jac(u))
            n_jac += 1
            cost = float(r @ r)
            A, g = J.T @ J, J.T @ r
            D = np.maximum(D, np.diag(A))
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if small:
                converged = True
                break
        else:
            mu, nu = mu * nu, nu * 2.0
    return u, converged, n_jac, cost0, cost, r, J


class Nuisance(NamedTuple):
    """Parameters of the inverse-model fit that the output error takes as known, with their
    covariance, so that their uncertainty reaches the output-error estimates.

    Attributes:
        spec: the inverse-model :class:`~ident.model.regressor.IdentSpec` (static).
        index: positions in its linear coordinates (base ones, e.g. inertias, c_F, c_0,
            viscous) whose uncertainty is propagated.
        cov: (n, n) their covariance [SI].
    """

    spec: object
    index: tuple[int, ...]
    cov: np.ndarray


NUISANCE_STEP = 1e-2
"""Central-difference step of the nuisance Jacobian, in units of each nuisance coordinate's
std: the propagation is linear over the coordinates' uncertainty, so the derivative is taken
over a small fraction of it (the truncation error, of order step^2, is then below 1e-4 of the
propagated variance; a step of 1e-3 gave the same std to 4 digits)."""


def _nuisance_jac(res, params: Params, plant: PlantConfig, nuisance: Nuisance, a: _Args):
    """d residual / d (nuisance coordinates) (R, n), central differences of the compiled
    residual ``res(a) -> (R,)`` (no program of its own: the residual is compiled already)."""
    from ident.model.regressor import linear_coords, with_linear_coords

    theta0 = np.asarray(linear_coords(nuisance.spec, params))
    sd = np.sqrt(np.maximum(np.diag(np.asarray(nuisance.cov, dtype=np.float64)), 0.0))
    steps = [max(NUISANCE_STEP * sd[j], 1e-9 * abs(theta0[i]), 1e-15)
             for j, i in enumerate(nuisance.index)]

    def at(job):
        i, dth = job
        th = theta0.copy()
        th[i] += dth
        p = with_linear_coords(params, nuisance.spec, jnp.asarray(th))
        return np.asarray(res(a._replace(params=p, plant=plant.replace(params=p))))

    jobs = [(i, sgn * h) for i, h in zip(nuisance.index, steps, strict=True)
            for sgn in (1.0, -1.0)]
    rs = _residuals_at(at, jobs)  # the 2 n evaluations are independent
    cols = [(rs[2 * j] - rs[2 * j + 1]) / (2.0 * h) for j, h in enumerate(steps)]
    return np.stack(cols, axis=1)


class OEFit(NamedTuple):
    """Outcome of :func:`fit_output_error`.

    Attributes:
        structure: the :class:`OEStructure` finally fitted (without the parameters the
            Fisher test held).
        names: (K,) all requested parameter names; values: (K,) estimates [SI] (held ones at
            their start values); std: (K,) cluster-robust std (NaN for held ones);
            rel_std_cr: (K,) relative Cramer-Rao std of the first pass (the Fisher test's
            number, for every requested parameter).
        held: names held at their start values by the Fisher test (not identifiable from
            this log; their bound is in ``rel_std_cr``).
        params, plant: the model with the estimates substituted.
        code: :class:`~ident.fit.codes.IdentCode`; message: what happened.
        iterations: Jacobian evaluations (accepted LM steps + 1) of the final pass; cost0,
            cost: initial / final sum of squared weighted residuals (data + prior rows);
            rms: (3,) [N m] RMS command residual per screw at the estimate; n_windows;
            elapsed_s: wall time [s].
        jacobian: how the Jacobians were taken (one of :data:`JACOBIANS`).
    """

    structure: OEStructure
    names: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    rel_std_cr: np.ndarray
    held: tuple[str, ...]
    params: Params
    plant: PlantConfig
    code: IdentCode
    message: str
    iterations: int
    cost0: float
    cost: float
    rms: np.ndarray
    n_windows: int
    elapsed_s: float
    jacobian: str = "central"


JACOBIAN_TEXT = {
    "central": f"central differences of the compiled residual (step {CENTRAL_STEP:g} in the "
               "log values)",
    "exact": "exact, forward mode through the closed-loop rollout",
    "fd": f"forward differences (step {FD_STEP:g} in the log values)",
}
"""How a report names each of :data:`JACOBIANS`."""


def _covariance(J, r, vals, data: OEData, n_prior_rows: int):
    """Plain Cramer-Rao and cluster-robust (over windows) covariance of the values.

    J (R, K) is d r / d u with u = log(value / scale), so d r / d value = J / value.
    """
    K = J.shape[1]
    M = int(np.shape(data.mask)[0])  # padding windows contribute zero rows
    nd = J.shape[0] - n_prior_rows
    Jp = J / vals[None, :]
    Jd, rd, Jpr = Jp[:nd], r[:nd], Jp[nd:]
    s2 = float(rd @ rd) / max(data.n_rows - K, 1)
    prior_part = Jpr.T @ Jpr
    H = Jd.T @ Jd / s2 + prior_part
    Hinv = np.linalg.pinv(H)
    # a direction the data do not see (a zero or dependent column) has an infinite bound;
    # pinv would report it as zero variance: mark every parameter that has weight in it
    Js = np.vstack([Jd / math.sqrt(max(s2, 1e-300)), Jpr]) * vals[None, :]
    _, sv, vt = np.linalg.svd(Js, full_matrices=False)
    null = sv <= 1e-10 * max(sv[0], 1e-300)
    bad = np.any(np.abs(vt[null]) > 1e-6, axis=0) if null.any() else np.zeros(K, bool)
    g = np.einsum("mkp,mk->mp", Jd.reshape(M, -1, K), rd.reshape(M, -1)) / s2
    cov_rob = Hinv @ (g.T @ g + prior_part) @ Hinv
    if bad.any():
        Hinv, cov_rob = Hinv.copy(), cov_rob.copy()
        Hinv[bad, bad] = np.inf
        cov_rob[bad, bad] = np.inf
    return Hinv, cov_rob


def fit_output_error(log, params: Params, plant: PlantConfig, structure: OEStructure | str,
                     *, info: CollectorInfo | None = None, prior: dict | None = None,
                     start: dict | None = None, cutoff_hz: float = 200.0,
                     pre_s: float = 0.02, post_s: float | None = None, max_steps: int = 30,
                     xtol: float = 1e-8, ftol: float = 1e-13,
                     fisher_limit: float = IDENTIFIABLE_REL_STD,
                     jacobian: str = "central", data: OEData | None = None,
                     nuisance: Nuisance | None = None, source: str = "log") -> OEFit:
    """Fit the reversal friction of a log by output error through the closed loop.

    Args:
        log: the run log (:class:`ident.logs.runlog.RunLog`) with ``extra.collector``.
        params: the model's parameters (e.g. the inverse-model fit); every value not fitted
            is taken from here.
        plant: the model's :class:`~ctrl.rig.plant.PlantConfig` (its ``params`` are replaced
            by ``params`` and its law by the structure's; torque limit and LuGre start
            values come from here).
        structure: an :class:`OEStructure` or a name from :data:`OE_STRUCTURES`.
        info: the collection PD (default :func:`collector_info` of the sidecar).
        prior: name -> (mean, std) Gaussian prior rows (e.g. the inverse-model Coulomb).
        start: name -> start value (default: the value in ``params`` / ``plant``).
        cutoff_hz, pre_s, post_s: :func:`oe_data_from_log`.
        max_steps: most Jacobian evaluations; xtol, ftol: see :func:`_levenberg_marquardt`.
        fisher_limit: :data:`IDENTIFIABLE_REL_STD`.
        jacobian: one of :data:`JACOBIANS`: ``"central"`` (central differences of the
            compiled residual, :data:`CENTRAL_STEP`), ``"exact"`` (forward mode through the
            rollout, a program of its own) or ``"fd"`` (forward differences, vmapped).
        data: precomputed :func:`oe_data_from_log` data (skips the windows' preparation).
        nuisance: inverse-model parameters taken as known whose covariance is added to the
            estimates' (linearised: G cov G^T with G the estimates' response to them).
        source: how errors name the log.

    Returns:
        :class:`OEFit` (``std`` includes the nuisance part). A fit whose final cost exceeds
        :data:`DIVERGENCE_FACTOR` times the initial one, or is not finite, has code DIVERGED
        and the start values.

    Raises:
        ValueError: an unknown structure name, a log without controller information,
            windows shorter than a reversal, non-positive start values, a prior or start
            for a parameter that is not fitted.
    """
    import time

    t0 = time.perf_counter()
    if isinstance(structure, str):
        if structure not in OE_STRUCTURES:
            raise ValueError(f"structure: expected one of {sorted(OE_STRUCTURES)}, got "
                             f"{structure!r}")
        structure = OE_STRUCTURES[structure]
    if jacobian not in JACOBIANS:
        raise ValueError(f"jacobian: expected one of {JACOBIANS}, got {jacobian!r}")
    info = collector_info(log.meta, source) if info is None else info
    plant = _fit_plant(plant, params, structure)
    if data is None:
        data, _ = oe_data_from_log(log, params, info, cutoff_hz=cutoff_hz, pre_s=pre_s,
                                   post_s=post_s, source=source)
    prior = dict(prior or {})
    start = dict(start or {})
    names = structure.fitted
    unknown = [n for n in list(prior) + list(start) if n not in names]
    if unknown:
        raise ValueError(f"fit_output_error: prior/start for parameters not fitted: {unknown}")
    start_all = {n: float(start[n]) if n in start else parameter_value(params, plant, n)
                 for n in names}
    bad = {n: v for n, v in start_all.items() if not v > 0}
    if bad:
        raise ValueError(f"fit_output_error: start values must be > 0 (the fit works on their "
                         f"logarithms), got {bad}")
    m = np.asarray(data.mask)[..., None]
    key = _info_key(info)
    # one compiled residual and Jacobian for every pass: the parameters the Fisher test
    # holds stay in the program at their start values (u = 0), and the host solves for the
    # others on their columns (a structure without them would compile both programs again)
    K = len(names)
    scale = np.asarray([start_all[n] for n in names])
    pm = np.asarray([prior[n][0] if n in prior else 0.0 for n in names])
    pisd = np.asarray([1.0 / prior[n][1] if n in prior else 0.0 for n in names])
    a = _fit_args(params, plant, data, scale, pm, pisd)
    data = a.data
    n_data = 3 * int(np.prod(np.shape(data.mask)))

    def embed(v, free):
        full = np.zeros(K)
        full[free] = v
        return full

    def rows(r, free):  # data rows, then the prior rows of the free parameters
        return np.concatenate([r[:n_data], r[n_data:][free]])

    last: dict = {}  # the latest residual (the LM's accepted trial is where J is next taken)

    def res_full(x):
        got = last.get(x.tobytes())
        if got is None:
            got = np.asarray(_res(structure, key, jnp.asarray(x), a))
            last.clear()
            last[x.tobytes()] = got
        return got

    if jacobian == "central":
        def res_jac(v, free):
            x = embed(v, free)
            r, J = _res_jac_central(structure, key, x, a, free, last.get(x.tobytes()))
            return rows(r, free), J[np.r_[np.arange(n_data), n_data + free]]
    else:
        rj = _res_jac_exact if jacobian == "exact" else _res_jac_fd
        parts = _window_parts(a, _jacobian_parts())

        def res_jac(v, free):
            r, J = _res_jac_parts(rj, structure, key, jnp.asarray(embed(v, free)), parts,
                                  n_data)
            keep = np.r_[np.arange(n_data), n_data + free]
            return rows(r, free), J[keep][:, free]

    # the residual's program is compiled here first unless it is compiled or compiling
    # already (a warm-up thread, :func:`warm_output_error`, compiles it, after the
    # Jacobian's where that has a program of its own: compiling it here meanwhile takes it
    # off the path)
    _res.warm(structure, key, jnp.asarray(np.zeros(K)), a)
    struct, held = structure, ()
    free = np.arange(K)
    rel_cr_all = np.full(K, np.nan)
    for first in (True, False):
        fitted = tuple(names[k] for k in free)
        u, ok, n_jac, c0, c1, r, J = _levenberg_marquardt(
            lambda v, f=free: rows(res_full(embed(v, f)), f),
            lambda v, f=free: res_jac(v, f), np.zeros(len(free)), max_steps, xtol, ftol)
        diverged = not (math.isfinite(c1) and c1 <= DIVERGENCE_FACTOR * c0)
        if diverged:
            u = np.zeros(len(free))
        vals = scale[free] * np.exp(u)
        if diverged or not (np.all(np.isfinite(J)) and np.all(np.isfinite(r))):
            nan = np.full((len(free), len(free)), np.nan)
            cov_cr, cov_rob = nan, nan
            break
        cov_cr, cov_rob = _covariance(J, r, vals, data, len(free))
        rel = np.sqrt(np.maximum(np.diag(cov_cr), 0.0)) / np.abs(vals)
        if first:
            rel_cr_all[free] = rel
            weak = tuple(n for n, rv in zip(fitted, rel, strict=True) if not rv <= fisher_limit)
            if weak and len(weak) < len(fitted) and not diverged:
                held, struct = weak, struct.without(weak)
                free = np.asarray([k for k in range(K) if names[k] not in set(weak)])
                continue
        break
    u_full = jnp.asarray(embed(u, free))
    if nuisance is not None and len(nuisance.index) and not diverged and np.all(
            np.isfinite(cov_rob)):
        Jn = _nuisance_jac(lambda a1: rows(np.asarray(_res(structure, key, u_full, a1)), free),
                           params, plant, nuisance, a)
        Jv = J / vals[None, :]
        G = -np.linalg.pinv(Jv.T @ Jv) @ (Jv.T @ Jn)
        cov_rob = cov_rob + G @ np.asarray(nuisance.cov) @ G.T
    values = scale.copy()
    std = np.full(K, np.nan)
    for j, k in enumerate(free):
        values[k] = vals[j]
        std[k] = math.sqrt(max(cov_rob[j, j], 0.0)) if np.isfinite(cov_rob[j, j]) else math.nan
    p_fit, pl_fit = _set(params, plant, names, jnp.asarray(values))
    # the RMS command residual per screw at the estimate, from the data rows of the residual
    # there (r = (sim - u) sqrt_w mask), without a rollout program of its own
    r_fit = res_full(np.asarray(u_full))[:n_data].reshape(m.shape[:2] + (3,))
    rms = np.sqrt(np.sum((r_fit / np.asarray(data.sqrt_w)) ** 2, axis=(0, 1)) / m.sum())
    if diverged:
        code, msg = IdentCode.DIVERGED, (f"diverged: final cost {c1:.3g} > "
                                         f"{DIVERGENCE_FACTOR:g} x the initial {c0:.3g}; "
                                         "start values kept")
    elif ok:
        code, msg = IdentCode.SUCCESS, f"converged ({n_jac} Jacobian evaluations)"
    else:
        code, msg = IdentCode.MAX_STEPS, f"stopped after {n_jac} Jacobian evaluations"
    if held:
        msg += (f"; not identifiable from this log (relative Cramer-Rao std > "
                f"{fisher_limit:g}), held at the start value: {', '.join(held)}")
    return OEFit(structure=struct, names=names, values=values, std=std,
                 rel_std_cr=rel_cr_all, held=held, params=p_fit, plant=pl_fit, code=code,
                 message=msg, iterations=n_jac, cost0=c0, cost=c1, rms=rms,
                 n_windows=data.n_windows, elapsed_s=time.perf_counter() - t0,
                 jacobian=jacobian)


def _fit_plant(plant: PlantConfig, params: Params, structure: OEStructure) -> PlantConfig:
    """The model plant of a fit: ``plant`` with ``params``, the structure's law and sub-steps
    (fixed: no adaptive sub-steps inside the differentiated rollout)."""
    fields = {f: getattr(plant, f) for f in plant.__dataclass_fields__}
    fields.update(params=params, friction_law=structure.friction_law,
                  coarse_substeps=0, substeps=structure.substeps)
    return PlantConfig(**fields)


def _fit_args(params: Params, plant: PlantConfig, data: OEData, scale, prior_mean,
              prior_isd) -> _Args:
    """The compiled residual's arguments: the data weighted by 1 / RMS of each screw's
    replayed command in the windows (a property of the data alone: weights from the
    residual at the start values made the objective, and with it the optimum, depend on the
    start: 25 starts ended up to 1.1 std apart), and (K,) scale and prior arrays."""
    m = np.asarray(data.mask)[..., None]
    u_rms = np.sqrt(np.sum(np.asarray(data.u) ** 2 * m, axis=(0, 1)) / m.sum())
    data = data._replace(sqrt_w=to_device(1.0 / np.maximum(u_rms, 1e-9)))
    return _Args(params=params, plant=plant, data=data, scale=to_device(scale, np.float64),
                 prior_mean=to_device(prior_mean, np.float64),
                 prior_isd=to_device(prior_isd, np.float64))


def warm_output_error(log, params: Params, plant: PlantConfig, structure: OEStructure | str,
                      *, info: CollectorInfo | None = None, cutoff_hz: float = 200.0,
                      pre_s: float = 0.02, post_s: float | None = None,
                      jacobian: str = "central", data: OEData | None = None,
                      source: str = "log", prefetch: bool = False) -> bool:
    """Compile the residual and Jacobian programs that :func:`fit_output_error` will use on
    ``log``, without running them (``ident.core.aot``'s ``warm``).

    For a worker thread started before the fit's inputs exist: the programs depend only on
    the shapes of the windows (the log's reversals, padded to :data:`WINDOW_QUANTUM` and
    :data:`COUNT_QUANTUM`) and on the structure and collection PD, not on the parameter
    values, so ``params`` may be the nominal ones the inverse model starts from; ``data``:
    the fit's windows, where the caller has them (else they are made from ``log``). A fit whose
    windows come out with other shapes compiles its own programs, as without the warm-up.
    ``prefetch``: also load programs an earlier process compiled (``ident.core.aot``'s
    ``prefetch``), for a warm process. Returns whether it compiled (or loaded) either
    program here (False: both compiled or compiling
    already, or read from the cache of an earlier process); never raises for a log the fit
    would refuse (the fit raises then).
    """
    try:
        if isinstance(structure, str):
            structure = OE_STRUCTURES[structure]
        info = collector_info(log.meta, source) if info is None else info
        plant = _fit_plant(plant, params, structure)
        if data is None:
            data, _ = oe_data_from_log(log, params, info, cutoff_hz=cutoff_hz, pre_s=pre_s,
                                       post_s=post_s, source=source)
        k = np.ones(len(structure.fitted))
        a = _fit_args(params, plant, data, k, 0.0 * k, 0.0 * k)
        key = _info_key(info)
        u = jnp.asarray(np.zeros(len(structure.fitted)))
        w = (lambda f: f.prefetch) if prefetch else (lambda f: f.warm)
        jac = False  # the central differences evaluate the residual's program
        if jacobian != "central":
            rj = _res_jac_exact if jacobian == "exact" else _res_jac_fd
            jac = w(rj)(structure, key, u, _window_parts(a, _jacobian_parts())[0])
        res = w(_res)(structure, key, u, a)  # (the fit may be compiling it already)
        return jac or res
    except (ValueError, KeyError, TypeError):
        return False


@exported_jit(static_argnames=("law", "substeps", "info_key"))
def _rollout_jit(law, substeps, info_key, params, plant, data):
    struct = OEStructure("rollout", law, ("screw_width",), substeps)
    return rollout(struct, params, plant, _INFO[info_key], data)


def rollout_compiled(struct: OEStructure, params: Params, plant: PlantConfig,
                     info: CollectorInfo, data: OEData):
    """:func:`rollout`, jitted: one compiled program per friction law, sub-step count,
    controller and shape (the structure's name and fitted parameters do not enter)."""
    return _rollout_jit(struct.friction_law, struct.substeps, _info_key(info), params, plant,
                        data)


def warm_rollout(struct: OEStructure, params: Params, plant: PlantConfig,
                 info: CollectorInfo, data: OEData, prefetch: bool = False) -> bool:
    """Compile :func:`rollout_compiled`'s program for these inputs without running it (with
    ``prefetch``, also load it where an earlier process compiled it)."""
    w = _rollout_jit.prefetch if prefetch else _rollout_jit.warm
    return w(struct.friction_law, struct.substeps, _info_key(info), params,
                             plant, data)
