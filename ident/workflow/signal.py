"""Signal processing of run logs: smoothing, derivatives, screw -> gait angles, IdentData.

Identification needs the gait angles q and their first two derivatives; the rig measures the
screw angles theta (encoders, quantised) and the platform attitude (AHRS, noisy, drifting).
The pipeline of :func:`ident_data_from_log` is

1. smooth theta and take its derivatives, either by a zero-phase Butterworth filter and
   finite differences (:func:`butter_derivatives`) or by a constant-acceleration / constant-
   jerk Kalman filter with an RTS smoother (:func:`kalman_derivatives`);
2. gait angles by forward kinematics of the smoothed theta (:func:`screw_to_gait`);
3. gait rates and accelerations by the exact kinematic map (:func:`gait_rates`):
   qd = (dL/dq)^-1 Ld and qdd = (dL/dq)^-1 (Ldd - h(q, qd)), with dL/dq = J G and
   h(q, qd) = d/dt(dL/dq) qd (the slider acceleration at zero qdd).

Why map screw rates instead of differentiating the FK angles: the noise model is known in
screw space (independent, quantised encoders), so filtering belongs there; the map is exact
(errors are those of theta's derivatives times a smooth, well-conditioned matrix), costs two
kinematics calls per sample, runs FK on smoothed angles only (never on raw glitches), and
keeps q, qd and qdd mutually consistent. Differentiating q = FK(theta_raw) instead filters a
nonlinear function of the noise; on the ISO cycle the study finds both equally accurate (to
three digits), so the choice rests on the reasons above.

The two smoothers have the same kind of frequency response. A zero-phase (forward-backward)
Butterworth filter of order n has gain 1 / (1 + (f/fc)^(2n)). The steady-state RTS smoother of
a model whose d-th derivative is white noise of spectral density q [unit^2 / s^(2d - 1)], with
measurement variance R at sample interval h, is the Wiener filter 1 / (1 + R h w^(2d) / q), so
with q = R h (2 pi fc)^(2d) it has gain 0.5 at fc, like the Butterworth one: the constant-
acceleration model (d = 3, white jerk) matches a filtfilt Butterworth of order 3, constant jerk
(d = 4) one of order 4. That is how this module derives the process noise from a cutoff;
the measurement variance comes from the encoder quantisation Delta^2 / 12 (Delta = 2 pi /
counts per revolution) plus any white noise. With q derived from the cutoff the smoothed
means do not depend on R at all (only the ratio q / R enters).

Kalman/RTS: :func:`kalman_derivatives` implements filterpy's ``KalmanFilter.batch_filter``
followed by ``rts_smoother`` exactly (same equations, same order), vectorised over axes, with
the data-independent covariance recursion run only until the gains have converged; filterpy
itself (:func:`kalman_derivatives_filterpy`) stays the reference (its Python loop takes about
6 s per axis for 1e5 samples on an idle core; this one about 30x less, measured by
``python -m experiments.studies.derivatives --bench-samples 100000``).

All functions here are host (NumPy/SciPy) tools, except the kinematics, which runs jitted.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.aot import exported_jit
from ident.core.chunks import map_chunks
from ident.core.errors import HipsimInputError
from ident.core.linalg3 import det3, matmul, solve3
from ident.fit.data import IdentData
from ident.logs.validate import LOAD_TIMINGS, TORQUE_TIMINGS
from ident.model.fk_solver import FKCode, forward_kinematics
from ident.model.leg_kinematics import kinematics
from ident.model.params import Params
from ident.model.transmission import lead_per_radian, screw_angles

__all__ = [
    "DEFAULT_AHRS_STD",
    "DEFAULT_CUTOFF_HZ",
    "DEFAULT_ENCODER_COUNTS",
    "FKError",
    "attitude_derivatives",
    "butter_derivatives",
    "encoder_quantise",
    "gait_rates",
    "ident_data_from_log",
    "kalman_derivatives",
    "kalman_derivatives_filterpy",
    "kalman_process_psd",
    "midpoints",
    "profile_screw_angles",
    "quantisation_std",
    "savgol_derivatives",
    "screw_to_gait",
]

DEFAULT_CUTOFF_HZ = 20.0
"""[Hz] default smoothing cutoff: 5x the highest harmonic (4 Hz) of the 1 s ISO walking cycle,
so the passband error there is (4/20)^8 = 3e-6 (Butterworth order 4, filtfilt). In
``experiments/studies/derivatives.py`` it is the best of 10/20/40 Hz for encoder quantisation
alone; with 10 counts or more of white noise 10 Hz does better, as long as the motion has
no content above about 4 Hz."""

DEFAULT_ENCODER_COUNTS = 10000
"""[counts/rev] encoder resolution assumed when a log does not say (a 2500-line quadrature
encoder; the paper does not give the rig's). Quantisation step 2 pi / 10000 = 6.3e-4 rad,
i.e. 1 um of slider travel with the 10 mm lead."""

DEFAULT_AHRS_STD = math.radians(0.1)
"""[rad] AHRS angle noise assumed for the attitude smoother (0.1 deg, a typical MEMS AHRS
dynamic accuracy; the paper gives none)."""

_KALMAN_MODELS = {"ca": 3, "cj": 4}  # state dimension: position and d - 1 derivatives
_MAX_MODAL_COND = 1e8  # modal LTI recursion round-off ~ cond * 1e-16: keep below 1e-8


class FKError(HipsimInputError):
    """Forward kinematics failed on some samples (the message names the first one)."""


def _as_2d(x, name):
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"{name}: expected shape (N, k) with N >= 2, got {x.shape}")
    bad = ~np.isfinite(x)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(
            f"{name}: non-finite value {float(x[i, j])!r} at sample {i}, column {j}")
    return x


def _check_rate(fs, cutoff_hz):
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs: expected a positive sample rate [Hz], got {fs!r}")
    if cutoff_hz is not None and not (0 < cutoff_hz < 0.5 * fs):
        raise ValueError(
            f"cutoff_hz: expected 0 < cutoff < fs/2 = {0.5 * fs} Hz, got {cutoff_hz!r}")


def quantisation_std(counts_per_rev: float = DEFAULT_ENCODER_COUNTS) -> float:
    """[rad] standard deviation Delta / sqrt(12) of the rounding error of an encoder angle.

    Uniform rounding error on [-Delta/2, Delta/2] with Delta = 2 pi / counts_per_rev; it is
    white to a good approximation while the screw turns more than a count per sample.
    """
    return 2.0 * math.pi / counts_per_rev / math.sqrt(12.0)


def encoder_quantise(theta, counts_per_rev: float = DEFAULT_ENCODER_COUNTS):
    """Round screw angles (...,) [rad] to whole encoder counts (returns rad)."""
    step = 2.0 * math.pi / counts_per_rev
    return np.round(np.asarray(theta, dtype=np.float64) / step) * step


def _central(xf, dt):
    """Five-point central first and second differences (edges: second-order np.gradient).

    For a sinusoid of angular frequency w the stencils' relative errors are (w h)^4 / 30 and
    (w h)^4 / 90: at 1 kHz, 3e-8 at 5 Hz (the top of the gait motion) and 8e-6 at a 20 Hz
    cutoff, where the filter has already halved the content.
    """
    xd = np.gradient(xf, dt, axis=0, edge_order=2)
    xdd = np.gradient(xd, dt, axis=0, edge_order=2)
    if xf.shape[0] >= 5:
        a, b, c, d, e = xf[:-4], xf[1:-3], xf[2:-2], xf[3:-1], xf[4:]
        xd[2:-2] = (a - 8 * b + 8 * d - e) / (12 * dt)
        xdd[2:-2] = (-a + 16 * b - 30 * c + 16 * d - e) / (12 * dt**2)
    return xd, xdd


def butter_derivatives(x, fs: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ, order: int = 4):
    """Zero-phase Butterworth smoothing, then central-difference derivatives.

    ``scipy.signal.sosfiltfilt`` (second-order sections, odd extension at the ends) applies
    the filter forwards and backwards: no delay, gain 1 / (1 + (f / fc)^(2 order)). The
    filtered signal has no content far above fc, so five-point differences add only a
    (w h)^4 bias. A Savitzky-Golay differentiator (:func:`savgol_derivatives`) smooths and
    differentiates in one FIR, but its stop band has side lobes that let high-frequency noise
    through, which differentiation amplifies by w and w^2 (compared in the study).

    Args:
        x: (N, k) or (N,) samples, uniformly spaced, any unit u.
        fs: [Hz] sample rate.
        cutoff_hz: [Hz] frequency of gain 0.5 (the -3 dB point of each pass).
        order: Butterworth order of each pass.

    Returns:
        (x_f, xd, xdd), each (N, k) [u, u/s, u/s^2]. The first and last few 1/cutoff seconds
        carry end transients; trim them.

    Raises:
        ValueError: bad shape, non-finite sample (named), or cutoff outside (0, fs/2).
    """
    from scipy import signal as sps  # scipy.signal takes 0.5 s to import: on use
    x = _as_2d(x, "x")
    _check_rate(fs, cutoff_hz)
    sos = sps.butter(order, cutoff_hz, btype="low", fs=fs, output="sos")
    # sosfiltfilt's default pad is a few samples; a pad of 3/fc keeps the end transient of
    # the odd extension out of the interior as far as the data length allows
    padlen = int(min(x.shape[0] - 1, max(3 * (2 * len(sos) + 1), round(3 * fs / cutoff_hz))))
    xf = sps.sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=padlen)
    xd, xdd = _central(xf, 1.0 / fs)
    return xf, xd, xdd


def _savgol_window(fs, cutoff_hz, polyorder):
    """Smallest odd window whose Savitzky-Golay smoothing gain at ``cutoff_hz`` is <= 0.5."""
    from scipy import signal as sps  # scipy.signal takes 0.5 s to import: on use
    w = 2 * math.pi * cutoff_hz / fs
    for half in range(polyorder // 2 + 1, int(20 * fs / cutoff_hz)):
        c = sps.savgol_coeffs(2 * half + 1, polyorder)
        k = np.arange(-half, half + 1)
        if abs(np.sum(c * np.cos(k * w))) <= 0.5:
            return 2 * half + 1
    raise ValueError(f"cutoff_hz: {cutoff_hz} Hz is too low for a Savitzky-Golay window")


def savgol_derivatives(x, fs: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ, polyorder: int = 3):
    """Savitzky-Golay smoothing and derivatives (a local polynomial fit per sample).

    The window is the shortest whose smoothing gain at ``cutoff_hz`` is 0.5, so that it can
    be compared with :func:`butter_derivatives` at the same bandwidth.

    Args:
        x: (N, k) or (N,) samples [u]; fs: [Hz] sample rate.
        cutoff_hz: [Hz] frequency of gain 0.5.
        polyorder: polynomial order (>= 2 for a second derivative).

    Returns:
        (x_f, xd, xdd), each (N, k) [u, u/s, u/s^2]; the ends use polynomial interpolation.

    Raises:
        ValueError: bad input, or a window longer than the data.
    """
    from scipy import signal as sps  # scipy.signal takes 0.5 s to import: on use
    x = _as_2d(x, "x")
    _check_rate(fs, cutoff_hz)
    n = _savgol_window(fs, cutoff_hz, polyorder)
    if n > x.shape[0]:
        raise ValueError(f"x: {x.shape[0]} samples, shorter than the {n}-sample window")
    dt = 1.0 / fs
    return tuple(sps.savgol_filter(x, n, polyorder, deriv=d, delta=dt, axis=0) for d in (0, 1, 2))


# ------------------------------------------------------------------------------- Kalman / RTS


def _model(model, dt):
    if model not in _KALMAN_MODELS:
        raise ValueError(f"model: expected one of {sorted(_KALMAN_MODELS)}, got {model!r}")
    from filterpy.common import Q_continuous_white_noise  # only the Kalman method needs it

    d = _KALMAN_MODELS[model]
    F = np.eye(d)
    for j in range(1, d):
        F += np.diag(np.full(d - j, dt**j / math.factorial(j)), j)
    return d, F, Q_continuous_white_noise(d, dt, 1.0)


def kalman_process_psd(meas_std, fs: float, cutoff_hz: float, model: str = "cj"):
    """Process-noise spectral density q giving the RTS smoother gain 0.5 at ``cutoff_hz``.

    q = R h (2 pi fc)^(2 d) with R = meas_std^2, h = 1/fs and d = 3 (``"ca"``: white jerk,
    q in u^2/s^5) or 4 (``"cj"``: white snap, u^2/s^7); see the module docstring.
    """
    d = _KALMAN_MODELS.get(model)
    if d is None:
        raise ValueError(f"model: expected one of {sorted(_KALMAN_MODELS)}, got {model!r}")
    return np.asarray(meas_std, dtype=np.float64) ** 2 / fs * (2 * math.pi * cutoff_hz) ** (2 * d)


def _kalman_setup(x, fs, meas_std, process_psd, cutoff_hz, model):
    x = _as_2d(x, "x")
    _check_rate(fs, cutoff_hz)
    k = x.shape[1]
    R = np.broadcast_to(np.asarray(meas_std, dtype=np.float64) ** 2, (k,)).copy()
    if not (np.isfinite(R).all() and (R > 0).all()):
        raise ValueError(f"meas_std: expected positive values, got {meas_std!r}")
    if (process_psd is None) == (cutoff_hz is None):
        raise ValueError("give exactly one of process_psd and cutoff_hz")
    if process_psd is None:
        process_psd = kalman_process_psd(np.sqrt(R), fs, cutoff_hz, model)
    qs = np.broadcast_to(np.asarray(process_psd, dtype=np.float64), (k,)).copy()
    if not (np.isfinite(qs).all() and (qs > 0).all()):
        raise ValueError(f"process_psd: expected positive values, got {process_psd!r}")
    dt = 1.0 / fs
    d, F, Q1 = _model(model, dt)
    # initial state: first sample, zero derivatives, with a wide prior. The rate's std is the
    # largest raw step over the first samples (noise included, so it errs wide); each higher
    # derivative's is the previous one times the smoother bandwidth (q/R)^(1/(2d)) [rad/s].
    m = min(x.shape[0], 20)
    wc = (qs / R / dt) ** (1.0 / (2 * d))
    s_v = np.max(np.abs(np.diff(x[:m], axis=0)), axis=0) / dt + np.sqrt(R) / dt
    P0 = np.zeros((k, d, d))
    P0[:, 0, 0] = R
    for j in range(1, d):
        P0[:, j, j] = (s_v * wc ** (j - 1)) ** 2
    x0 = np.zeros((k, d))
    x0[:, 0] = x[0]
    return x, R, qs[:, None, None] * Q1, F, P0, x0


def kalman_derivatives_filterpy(x, fs, meas_std, process_psd=None, cutoff_hz=None,
                                model: str = "cj"):
    """Reference: filterpy ``KalmanFilter.batch_filter`` + ``rts_smoother``, one axis at a time.

    Same arguments and returns as :func:`kalman_derivatives`; slow (about 6 s per axis for
    1e5 samples), for tests and spot checks.
    """
    from filterpy.kalman import KalmanFilter  # the reference only (importing it takes 0.8 s)

    x, R, Q, F, P0, x0 = _kalman_setup(x, fs, meas_std, process_psd, cutoff_hz, model)
    d = F.shape[0]
    out = np.empty((x.shape[0], x.shape[1], d))
    for j in range(x.shape[1]):
        kf = KalmanFilter(dim_x=d, dim_z=1)
        kf.F, kf.Q = F, Q[j]
        kf.H = np.eye(1, d)
        kf.R = np.array([[R[j]]])
        kf.x, kf.P = x0[j][:, None], P0[j].copy()
        mu, cov, _, _ = kf.batch_filter(x[:, j])
        xs, _, _, _ = kf.rts_smoother(mu, cov)
        out[:, j] = xs[:, :, 0]
    return out[..., 0], out[..., 1], out[..., 2]


def _gains(F, Q, R, P0, n, rtol=1e-13):
    """Data-independent part: filter gains K_n and smoother gains C_n, until they converge.

    Returns (K (m, k, d), C (m, k, d, d), m): for n >= m - 1 the last entry holds.
    """
    k, d, _ = Q.shape
    eye = np.eye(d)
    Ks, Pposts, Ppriors = [], [], []
    P = P0
    for i in range(n):
        Pp = F @ P @ F.T + Q  # prior covariance at step i
        K = Pp[:, :, 0] / (Pp[:, 0, 0] + R)[:, None]
        IKH = eye - K[:, :, None] * eye[0][None, None, :]
        P = IKH @ Pp @ np.swapaxes(IKH, 1, 2) + R[:, None, None] * K[:, :, None] * K[:, None, :]
        Ks.append(K)
        Pposts.append(P)
        Ppriors.append(Pp)
        if i > 10 and np.all(np.abs(K - Ks[-2]) <= rtol * np.abs(K)) and np.all(
                np.abs(P - Pposts[-2]) <= rtol * np.abs(P) + 1e-300):
            break
    m = len(Ks)
    Pposts, Ppriors = np.stack(Pposts), np.stack(Ppriors)
    # C_i = P_post[i] F^T P_prior[i+1]^-1; beyond the converged step P_prior[i+1] = P_prior[-1]
    Pnext = np.concatenate([Ppriors[1:], Ppriors[-1:]], axis=0)
    C = np.swapaxes(np.linalg.solve(Pnext, F @ Pposts), -1, -2)  # symmetric P's
    return np.stack(Ks), C, m


def kalman_derivatives(x, fs: float, meas_std, process_psd=None, cutoff_hz=None,
                       model: str = "cj"):
    """Kalman filter + RTS smoother per axis, vectorised over axes (filterpy's equations).

    Model per axis: state (x, x', x'') (``"ca"``, white jerk) or (x, x', x'', x''')
    (``"cj"``, white snap), F the exact Taylor transition, Q filterpy's
    ``Q_continuous_white_noise(d, 1/fs, q)``, H = [1, 0, ...], measurement variance
    R = meas_std^2. Start: the first sample with zero derivatives and a wide prior
    (documented in the code); the first and last few 1/cutoff seconds should be trimmed.

    Args:
        x: (N, k) or (N,) samples [u], uniformly spaced.
        fs: [Hz] sample rate.
        meas_std: scalar or (k,) [u] measurement noise std; for encoders
            ``quantisation_std(counts)`` combined with any white noise,
            sqrt(Delta^2/12 + sigma^2); for the AHRS its angle noise.
        process_psd: scalar or (k,) spectral density q of the white highest derivative.
        cutoff_hz: [Hz] alternative to ``process_psd``: q from :func:`kalman_process_psd`
            (give exactly one of the two).
        model: ``"cj"`` (constant jerk, default) or ``"ca"`` (constant acceleration). At the
            same cutoff "cj" has the 8th-order roll-off of the default Butterworth filter and
            is as accurate; "ca" rolls off at 6th order: 4-7 % more acceleration noise, and a
            larger pass-band bias at low cutoffs (2x at 10 Hz on the ISO cycle), though its
            end transient is shorter (2/fc instead of 3/fc).

    Returns:
        (x_s, xd, xdd), each (N, k) [u, u/s, u/s^2], the smoothed state.

    Raises:
        ValueError: bad shapes or values (named), or both/neither of process_psd, cutoff_hz.
    """
    x, R, Q, F, P0, x0 = _kalman_setup(x, fs, meas_std, process_psd, cutoff_hz, model)
    n = x.shape[0]
    K, C, m = _gains(F, Q, R, P0, n)
    d = F.shape[0]
    eye = np.eye(d)
    # forward filter: x_post[i] = (I - K_i H) F x_post[i-1] + K_i z_i; the transient gains
    # by a loop, then the converged gain as a linear time-invariant recursion
    post = np.empty((n, *x0.shape))
    s = x0
    for i in range(m):
        s = s @ F.T
        s = s + K[i] * (x[i] - s[:, 0])[:, None]
        post[i] = s
    if n > m:
        A = (eye - K[-1][:, :, None] * eye[0]) @ F
        post[m:] = _lti(A, K[-1][None] * x[m:, :, None], post[m - 1])
    # RTS smoother: x_s[i] = C_i x_s[i+1] + (I - C_i F) x_post[i], backwards in i; the
    # converged gain holds for i >= m - 1 (P_post[i] and P_prior[i+1] are steady there)
    out = np.empty_like(post)
    out[-1] = post[-1]
    lo = max(m - 1, 0)
    if n - 1 > lo:
        Cs = C[-1]
        u = np.einsum("kij,nkj->nki", eye - Cs @ F, post[lo:n - 1])
        out[lo:n - 1] = _lti(Cs, u[::-1], post[-1])[::-1]
    for i in range(min(lo, n - 1) - 1, -1, -1):
        out[i] = post[i] + np.einsum("kij,kj->ki", C[i], out[i + 1] - post[i] @ F.T)
    return out[..., 0], out[..., 1], out[..., 2]


def _lti(A, u, s_init):
    """s[n] = A s[n-1] + u[n] for n = 0..N-1 with s[-1] = s_init, by modal decomposition.

    A: (k, d, d) per axis; u: (N, k, d); s_init: (k, d). Each axis's A (a stable filter
    matrix with distinct eigenvalues) is diagonalised, A = V diag(lam) V^-1, and each mode
    w = V^-1 s runs through ``scipy.signal.lfilter`` (C speed) as w[n] = lam w[n-1] + g[n].
    The states differ in scale by powers of the bandwidth, so A is first balanced by a
    diagonal similarity (``scipy.linalg.matrix_balance``); the balanced eigenvector matrix
    has condition number 5-600 for cutoffs of 2-100 Hz at 1 kHz (larger at low cutoffs,
    where the eigenvalues crowd towards 1). Above ``_MAX_MODAL_COND`` the axis runs as a plain
    loop instead. Agreement with filterpy and with the loop is checked in the tests.
    """
    import scipy.linalg
    from scipy import signal as sps  # scipy.signal takes 0.5 s to import: on use
    k, d, _ = A.shape
    out = np.empty(u.shape, dtype=np.float64)
    for j in range(k):
        # B = T^-1 A T with T = diag(scale)
        B, (scale, _) = scipy.linalg.matrix_balance(A[j], permute=False, separate=True)
        lam, V = np.linalg.eig(B)
        if np.linalg.cond(V) > _MAX_MODAL_COND:  # nearly defective: plain loop, exact
            s = s_init[j]
            for i in range(u.shape[0]):
                s = A[j] @ s + u[i, j]
                out[i, j] = s
            continue
        V = scale[:, None] * V  # eigenvectors of A
        Vi = np.linalg.inv(V)
        g = u[:, j] @ Vi.T  # (N, d) complex
        w0 = Vi @ s_init[j]
        w = np.empty_like(g)
        for r in range(d):
            w[:, r], _ = sps.lfilter([1.0], [1.0, -lam[r]], g[:, r], zi=[lam[r] * w0[r]])
        out[:, j] = (w @ V.T).real
    return out


# -------------------------------------------------------------------------- screw -> gait


def profile_screw_angles(params: Params, profile, t):
    """Exact screw angles and their derivatives along a profile (synthetic truth).

    Args:
        params: manipulator parameters.
        profile: :class:`ident.model.profiles.Profile`.
        t: (N,) [s] times.

    Returns:
        (theta, theta_d, theta_dd), each (N, 3) numpy [rad, rad/s, rad/s^2], with
        theta = 2 pi L_1(q(t)) / p.
    """
    return tuple(np.asarray(v) for v in _profile_screw(params, profile,
                                                       jnp.asarray(t, dtype=jnp.float64)))


@jax.jit
def _profile_screw(params, profile, t):
    k = kinematics(params, *profile.angles(t))
    return (screw_angles(params, k.L[..., 0, :]), screw_angles(params, k.Ld),
            screw_angles(params, k.Ldd))


def screw_to_gait(params: Params, theta, q0=None, tol: float = 1e-12, first_sample: int = 0):
    """Gait angles from screw angles by forward kinematics, every result checked.

    Args:
        params: manipulator parameters.
        theta: (N, 3) [rad] screw angles (theta_i = 2 pi L_1i / p).
        q0: (3,) or (N, 3) [rad] Newton start per sample: the AHRS attitude of platform 1
            (within a few degrees, so Newton needs 3-4 iterations) or None for the home pose
            (gait angles within +-30 deg converge from there too, in a few more).
        tol: [m] slider-height tolerance of the Newton iteration.
        first_sample: index of ``theta[0]`` in the log, so that errors name log samples.

    Returns:
        (q (N, 3) [rad], code (N,) int, all 0): the gait angles and the FK result codes.

    Raises:
        ValueError: bad shapes or non-finite input (named).
        FKError: if any sample fails to converge; names the first failing sample, its
            screw angles, the reason (:class:`~ident.model.fk_solver.FKCode`) and how many
            samples failed.
    """
    theta = _as_2d(theta, "theta")
    if theta.shape[1] != 3:
        raise ValueError(f"theta: expected shape (N, 3), got {theta.shape}")
    if q0 is not None:
        q0 = np.asarray(q0, dtype=np.float64)
        if q0.shape not in ((3,), theta.shape):
            raise ValueError(f"q0: expected shape (3,) or {theta.shape}, got {q0.shape}")
        if not np.isfinite(q0).all():
            i = int(np.argwhere(~np.isfinite(q0))[0][0])
            raise ValueError(f"q0: non-finite start at sample {i}")
    L1 = theta * (float(params.screw_lead) / (2 * np.pi))  # slider_heights, on the host
    starts = np.broadcast_to(np.zeros(3) if q0 is None else q0, theta.shape)
    res = map_chunks(lambda L, s: forward_kinematics(params, L, s, tol=tol), L1, starts)
    code = np.asarray(res.code)
    bad = np.flatnonzero(code != 0)
    if bad.size:
        i = int(bad[0])
        raise FKError(
            f"forward kinematics failed at sample {i + first_sample} (theta = "
            f"{theta[i].tolist()} rad): "
            f"{FKCode.describe(code[i])} (code {int(code[i])}, residual "
            f"{float(res.residual[i]):.3g} m); {bad.size} of {code.size} samples failed"
        )
    return np.asarray(res.q), code


@exported_jit
def _gait_rates(params, q, Ld, Ldd):
    z = jnp.zeros_like(q)
    k0 = kinematics(params, q, z, z)
    A = matmul(k0.J, k0.G)  # dL/dq [m/rad]
    qd = solve3(A, Ld)
    h = kinematics(params, q, qd, z).Ldd  # d/dt(dL/dq) qd: slider acceleration at qdd = 0
    qdd = solve3(A, Ldd - h)
    scale = jnp.max(jnp.abs(A), axis=(-1, -2))
    return qd, qdd, det3(A) / scale**3


def gait_rates(params: Params, q, theta_d, theta_dd, min_det: float = 1e-6):
    """Gait rates and accelerations by the kinematic map from screw rates.

    qd = (dL/dq)^-1 Ld, qdd = (dL/dq)^-1 (Ldd - h(q, qd)), with L-dot = p theta-dot / (2 pi),
    dL/dq = J G and h = d/dt(dL/dq) qd, the slider acceleration at zero gait acceleration.

    Args:
        params: manipulator parameters.
        q: (N, 3) [rad] gait angles (from :func:`screw_to_gait`).
        theta_d, theta_dd: (N, 3) [rad/s, rad/s^2] screw rates and accelerations.
        min_det: [1] smallest accepted |det(dL/dq)| / max|dL/dq|^3; below it the map is
            near-singular (the rig's gait poses give about 1e-2).

    Returns:
        (qd, qdd), each (N, 3) numpy [rad/s, rad/s^2].

    Raises:
        ValueError: shapes disagree, or dL/dq is near-singular at a sample (named).
    """
    q = _as_2d(q, "q")
    theta_d, theta_dd = _as_2d(theta_d, "theta_d"), _as_2d(theta_dd, "theta_dd")
    if not (q.shape == theta_d.shape == theta_dd.shape and q.shape[1] == 3):
        raise ValueError(f"q, theta_d, theta_dd: expected equal shapes (N, 3), got {q.shape}, "
                         f"{theta_d.shape}, {theta_dd.shape}")
    c = float(lead_per_radian(params))
    qd, qdd, rel_det = map_chunks(lambda *a: _gait_rates(params, *a), q, c * theta_d,
                                c * theta_dd)
    rel_det = np.asarray(rel_det)
    bad = np.flatnonzero(np.abs(rel_det) < min_det)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"gait_rates: dL/dq is near-singular at sample {i} (relative det "
                         f"{rel_det[i]:.3g} < {min_det}, q = {q[i].tolist()} rad)")
    return np.asarray(qd), np.asarray(qdd)


# ------------------------------------------------------------------------------ from a log


def midpoints(x):
    """Values half a sample later: (N, ...) -> (N, ...), row k at t_k + h/2 (h = 1/rate).

    Cubic (four-point Lagrange) interpolation (-x[k-1] + 9 x[k] + 9 x[k+1] - x[k+2]) / 16,
    error 3/128 h^4 x^(4) (at 1 kHz: 2.3e-14 per unit of the fourth derivative, for a
    smoothed screw angle far below the quantisation); linear over the first and the last
    interval, and the last row extrapolated linearly (1.5 x[N-1] - 0.5 x[N-2]). Meant for
    smoothed signals: interpolation removes no noise.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] < 2:
        raise ValueError(f"midpoints: need at least 2 samples, got {x.shape[0]}")
    out = np.empty_like(x)
    out[:-1] = 0.5 * (x[:-1] + x[1:])
    if x.shape[0] >= 4:
        out[1:-2] = (9.0 * (x[1:-2] + x[2:-1]) - x[:-3] - x[3:]) / 16.0
    out[-1] = 1.5 * x[-1] - 0.5 * x[-2]
    return out


def warm_kinematics(params: Params, tol: float = 1e-12) -> None:
    """Compile the chunk programs of :func:`screw_to_gait` and :func:`gait_rates` for
    ``params``' signature without running them (``ident.core.aot``'s ``warm``): for a
    warm-up thread started before a log's derivatives are computed, so that these compiles
    run beside the caller's replay of the log. The programs depend on the chunk's shape, not
    on the log (:data:`ident.core.chunks.CHUNK` rows); one that an earlier process compiled
    is only looked up by the call."""
    from ident.core.chunks import CHUNK
    from ident.model.fk_solver import warm_forward_kinematics

    warm_forward_kinematics(params, CHUNK, tol=tol)  # screw_to_gait's defaults otherwise
    rows = np.zeros((CHUNK, 3))
    _gait_rates.warm(params, rows, rows, rows)


def _half_sample_earlier(x):
    """Values half a sample earlier, (N,) -> (N,): row k at t_k - h/2 (:func:`midpoints`
    shifted by one row; the first row extrapolated linearly)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    out[1:] = midpoints(x)[:-1]
    out[0] = 1.5 * x[0] - 0.5 * x[1]
    return out


def _log_rate(log):
    fs = float(log.sample_rate)
    dt = np.diff(np.asarray(log.t, dtype=np.float64))
    dev = np.abs(dt * fs - 1.0)
    if dev.size and dev.max() > 0.01:
        i = int(np.argmax(dev))
        raise ValueError(
            f"log: sample interval t[{i + 1}] - t[{i}] = {dt[i]:.6g} s deviates from 1/fs = "
            f"{1 / fs:.6g} s by {100 * dev[i]:.3g} % (> 1 %); derivatives need uniform samples")
    return fs


def _smooth(x, fs, method, cutoff_hz, order, model, meas_std):
    if method == "butter":
        return butter_derivatives(x, fs, cutoff_hz, order)
    if method == "kalman":
        return kalman_derivatives(x, fs, meas_std, cutoff_hz=cutoff_hz, model=model)
    raise ValueError(f"method: expected 'butter' or 'kalman', got {method!r}")


def attitude_derivatives(log, method: str = "butter", cutoff_hz: float = DEFAULT_CUTOFF_HZ,
                         order: int = 4, model: str = "cj", meas_std: float = DEFAULT_AHRS_STD):
    """Smoothed AHRS attitude and its rates, (N, 2, 3) each [rad, rad/s, rad/s^2].

    Same smoothers as for the screws. The AHRS is much noisier than the encoders relative to
    the motion (and drifts), so identification uses the screw path; this serves checks and
    the comparison in the study.
    """
    fs = _log_rate(log)
    att = np.asarray(log.attitude, dtype=np.float64).reshape(-1, 6)
    out = _smooth(att, fs, method, cutoff_hz, order, model, meas_std)
    return tuple(v.reshape(-1, 2, 3) for v in out)


def ident_data_from_log(log, params: Params, method: str = "butter",
                        cutoff_hz: float = DEFAULT_CUTOFF_HZ, trim_s: float | None = None, *,
                        order: int = 4, model: str = "cj",
                        counts_per_rev: float = DEFAULT_ENCODER_COUNTS,
                        meas_std: float | None = None, filter_load: bool = False,
                        filter_tau: bool = False, warm_start: str = "attitude",
                        torque_timing: str | None = None,
                        load_timing: str | None = None) -> IdentData:
    """Identification inputs from a run log: gait q, qd, qdd, load and tau, sample-aligned.

    Steps: smooth theta and differentiate (``method``), align the motion with the torque
    (below), trim ``trim_s`` from both ends, gait angles by FK of the smoothed theta
    (:func:`screw_to_gait`), gait rates by the kinematic map (:func:`gait_rates`).

    Torque timing: with ``torque_timing`` ``"period"`` (the sidecar's default) row k's torque
    is the mean over [t_k, t_k + h), which is the torque of the period's midpoint to second
    order; so the smoothed theta, its rates and the load are interpolated to t_k + h/2
    (:func:`midpoints`), and sample k of the result pairs them with tau[k]. With
    ``"instant"`` everything stays at t_k. Pairing a period-mean torque with the motion at
    t_k instead is a lag of h/2 = 0.5 ms, which matters where the torque changes fast, at
    the velocity reversals (``docs/identification.md``, "Torque timing").

    Load timing: the load is brought to the torque's instant too. A load cell sampled at t_k
    (``load_timing`` ``"instant"``, the sidecar's default) is interpolated to t_k + h/2 with
    the motion when the torque is a period mean. A load held over the period (``"period"``:
    the simulator's loading system, constant over [t_k, t_k + h)) already is the period's
    value and is used as it is (with an instant torque it is moved half a sample earlier).
    Interpolating a held load by half a sample mixes in its neighbours' values: on the
    default simulated log that is 7 N RMS (up to 40 N where the ISO load changes fastest),
    which through the hip friction c_F * F biases the platform inertias by up to 1 % and
    c_0 by 1.5 % (``docs/identification.md``, "Load timing").

    Load and torque: every filter here is zero-phase, so filtered and unfiltered signals stay
    aligned sample for sample whichever are filtered; by default neither is. The torque is the
    output of the fit: least squares already averages white torque noise, and a low-pass
    would smear the torque steps of Coulomb friction at velocity reversals, which the model
    evaluated on (q, qd) keeps sharp. The load is an input of eq. 16, so its noise is an
    errors-in-variables error, but a small one (attenuation bias sigma_noise^2 /
    var(load), 1e-4 for 10 N of noise on the ISO load's 1000 N spread), whereas a 20 Hz
    filter rounds the corners of the ISO load curve by up to 60 N (2 %). ``filter_load`` /
    ``filter_tau`` apply the same Butterworth filter as theta (e.g. before decimating).

    Args:
        log: :class:`ident.logs.runlog.RunLog` (uniform sampling, rate ``log.sample_rate``).
        params: manipulator parameters (geometry and screw lead used here).
        method: ``"butter"`` (:func:`butter_derivatives`) or ``"kalman"``
            (:func:`kalman_derivatives`, process noise from ``cutoff_hz``).
        cutoff_hz: [Hz] smoothing bandwidth (gain 0.5) of either method.
        trim_s: [s] removed from each end (end transients); default 4 / cutoff_hz (0.2 s at
            20 Hz; the study shows the end errors have decayed below the noise by 3/fc).
        order: Butterworth order per pass.
        model: Kalman model, ``"cj"`` or ``"ca"`` (see :func:`kalman_derivatives`).
        counts_per_rev: [counts/rev] encoder resolution, for the default ``meas_std``.
        meas_std: [rad] screw-angle noise std for the Kalman model; default the encoder
            quantisation ``quantisation_std(counts_per_rev)``. With the process noise derived
            from ``cutoff_hz`` the smoothed values do not depend on it.
        filter_load, filter_tau: apply the Butterworth filter to load / tau (see above).
        torque_timing: ``"period"`` or ``"instant"`` (above); default the log's sidecar
            ``torque_timing``.
        load_timing: ``"instant"`` or ``"period"`` (above); default the log's sidecar
            ``load_timing``.
        warm_start: ``"attitude"`` (FK starts from the AHRS attitude of platform 1; if
            that fails anywhere, everything is retried from home) or ``"home"`` (from zero
            gait angles).

    Returns:
        :class:`ident.fit.data.IdentData`, validated, samples ``n0 .. N - n0 - 1`` of the
        log with n0 = ceil(trim_s * fs).

    Raises:
        ValueError: bad options, non-uniform sampling, too short a log for the trim (all
            named); FKError naming the log sample where forward kinematics fails.
    """
    fs = _log_rate(log)
    _check_rate(fs, cutoff_hz)
    if warm_start not in ("attitude", "home"):
        raise ValueError(f"warm_start: expected 'attitude' or 'home', got {warm_start!r}")
    trim_s = 4.0 / cutoff_hz if trim_s is None else float(trim_s)
    n = log.n_samples
    n0 = int(math.ceil(trim_s * fs - 1e-9))
    if not (trim_s >= 0 and n - 2 * n0 >= 2):
        raise ValueError(f"trim_s = {trim_s} s removes {n0} samples from each end of a log of "
                         f"{n} samples; need trim_s >= 0 and at least 2 samples left")
    keep = slice(n0, n - n0)
    meas = quantisation_std(counts_per_rev) if meas_std is None else meas_std
    timing = log.meta.get("torque_timing", "period") if torque_timing is None else torque_timing
    if timing not in TORQUE_TIMINGS:
        raise ValueError(f"torque_timing: expected one of {list(TORQUE_TIMINGS)}, got "
                         f"{timing!r}")
    load_t = log.meta.get("load_timing", "instant") if load_timing is None else load_timing
    if load_t not in LOAD_TIMINGS:
        raise ValueError(f"load_timing: expected one of {list(LOAD_TIMINGS)}, got {load_t!r}")
    smoothed = _smooth(log.theta, fs, method, cutoff_hz, order, model, meas)
    load = np.asarray(log.load, dtype=np.float64)
    if filter_load:
        load = butter_derivatives(load, fs, cutoff_hz, order)[0][:, 0]
    if timing == "period":
        smoothed = tuple(midpoints(v) for v in smoothed)
        if load_t == "instant":
            load = midpoints(load)
    elif load_t == "period":  # held over [t_k, t_k + h): its value at t_k - h/2 -> t_k
        load = _half_sample_earlier(load)
    theta, theta_d, theta_dd = (v[keep] for v in smoothed)
    q0 = None
    if warm_start == "attitude":
        q0 = np.asarray(log.attitude, dtype=np.float64)[keep, 0]
        q0 = np.where(np.isfinite(q0), q0, 0.0)
    try:
        q, _ = screw_to_gait(params, theta, q0, first_sample=n0)
    except FKError:
        if q0 is None:
            raise
        # a bad AHRS start (drift, dropout) must not fail a good sample: retry from home,
        # whose error (if it fails too) is the one reported
        q, _ = screw_to_gait(params, theta, None, first_sample=n0)
    qd, qdd = gait_rates(params, q, theta_d, theta_dd)
    tau = np.asarray(log.tau, dtype=np.float64)
    if filter_tau:
        tau = butter_derivatives(tau, fs, cutoff_hz, order)[0]
    return IdentData(q=q, qd=qd, qdd=qdd, load=load[keep].copy(), tau=tau[keep].copy()).validate()
