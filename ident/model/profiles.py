"""Periodic motion profiles: gait angles (FE, AA, IER) and axial load over a cycle.

Angles are a fitted Fourier series, the load a periodic piecewise-linear interpolation; CSV
profiles are loaded by :func:`load_profile_csv`. The format is described in docs/model.md,
section "ident.model.profiles".
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.aot import exported_jit
from ident.core.errors import HipsimInputError
from ident.core.transfer import to_device
from ident.model.data import dataset_path

__all__ = [
    "Profile",
    "ProfileError",
    "load_profile_csv",
    "declared_period",
    "fit_profile",
    "iso14242_walking",
    "sinusoid_profile",
    "builtin_profile",
    "BUILTIN_PROFILES",
    "fourier_profile",
    "write_profile_csv",
    "PROFILE_CSV_MARK",
]


class ProfileError(HipsimInputError):
    """A profile file or table is malformed (the message names file, column and row)."""


@dataclass(frozen=True)
class Profile:
    """Periodic gait-angle and load trajectory.

    Attributes:
        a0: (3,) [rad] mean of FE, AA, IER.
        a: (3, K) [rad] cosine coefficients of harmonics 1..K.
        b: (3, K) [rad] sine coefficients of harmonics 1..K.
        load_phase: (M,) [1] phases of the load samples in [0, 1), increasing.
        load_values: (M,) [N] axial load samples.
        period: [s] cycle period (static).
        name: profile name (static).
    """

    a0: jax.Array
    a: jax.Array
    b: jax.Array
    load_phase: jax.Array
    load_values: jax.Array
    period: float = 1.0
    name: str = "profile"

    @property
    def n_harmonics(self) -> int:
        return int(self.a.shape[-1])

    def angles(self, t):
        """Gait angles, rates, accelerations at times t (...,) [s] -> three (..., 3) arrays.

        Host values (no tracer in ``t`` or the profile) run through one compiled program in
        fixed-size chunks, whatever their number (op by op, every new length compiled a
        dozen small programs); traced ones are computed inline.
        """
        if _on_host(self, t):
            return _host_rows(_angles_rows, self, t)
        return _angles(self, t)

    def load(self, t):
        """Axial load [N] at times t (...,) [s]: periodic linear interpolation (host values
        as in :meth:`angles`)."""
        if _on_host(self, t):
            return _host_rows(_load_rows, self, t)
        return _load(self, t)

    def load_rate(self, t):
        """d(load)/dt [N/s] at times t (...,) [s] (piecewise constant)."""
        t = jnp.asarray(t, dtype=jnp.float64)
        phase = jnp.mod(t / self.period, 1.0)
        xp = jnp.concatenate([self.load_phase, self.load_phase[:1] + 1.0])
        fp = jnp.concatenate([self.load_values, self.load_values[:1]])
        idx = jnp.clip(jnp.searchsorted(xp, phase, side="right") - 1, 0, xp.shape[0] - 2)
        return (fp[idx + 1] - fp[idx]) / (xp[idx + 1] - xp[idx]) / self.period

    def __call__(self, t):
        """(q, qd, qdd, load) at times t [s]."""
        q, qd, qdd = self.angles(t)
        return q, qd, qdd, self.load(t)

    def sample(self, n: int, cycles: float = 1.0):
        """Evenly spaced times (n,) [s] over ``cycles`` cycles (end point excluded)."""
        return jnp.asarray(np.arange(n) * (cycles * self.period / n))

    def with_harmonics(self, n: int) -> Profile:
        """The same trajectory written with ``n`` harmonics (``n >= n_harmonics``; the added
        ones have zero coefficients): its values are the same bits (each sum over the
        harmonics only gains exact zeros), and profiles with one harmonic count and load table
        length share their compiled closed-loop programs."""
        n = int(n)
        k = self.n_harmonics
        if n < k:
            raise ProfileError(f"with_harmonics: expected at least the profile's {k} "
                               f"harmonics, got {n}")
        if n == k:
            return self
        def padded(c):  # on the host: eager device ops would compile small programs
            c = np.asarray(c)
            return to_device(np.concatenate([c, np.zeros(c.shape[:-1] + (n - k,), c.dtype)],
                                            axis=-1))

        return dataclasses.replace(self, a=padded(self.a), b=padded(self.b))

    def with_period(self, period: float) -> Profile:
        if not period > 0:
            raise ProfileError(f"period: expected > 0 s, got {period}")
        return dataclasses.replace(self, period=float(period))


jax.tree_util.register_dataclass(
    Profile, data_fields=["a0", "a", "b", "load_phase", "load_values"],
    meta_fields=["period", "name"],
)


def _angles(profile: Profile, t):
    t = jnp.asarray(t, dtype=jnp.float64)
    k = jnp.arange(1, profile.n_harmonics + 1, dtype=jnp.float64)
    w = 2 * jnp.pi * k / profile.period  # (K,)
    ph = t[..., None] * w  # (..., K)
    c, s = jnp.cos(ph), jnp.sin(ph)
    q = profile.a0 + jnp.einsum("...k,ik->...i", c, profile.a) + jnp.einsum(
        "...k,ik->...i", s, profile.b)
    qd = jnp.einsum("...k,ik->...i", -s * w, profile.a) + jnp.einsum(
        "...k,ik->...i", c * w, profile.b)
    qdd = jnp.einsum("...k,ik->...i", -c * w**2, profile.a) + jnp.einsum(
        "...k,ik->...i", -s * w**2, profile.b)
    return q, qd, qdd


def _load(profile: Profile, t):
    t = jnp.asarray(t, dtype=jnp.float64)
    phase = jnp.mod(t / profile.period, 1.0)
    xp = jnp.concatenate([profile.load_phase, profile.load_phase[:1] + 1.0])
    fp = jnp.concatenate([profile.load_values, profile.load_values[:1]])
    return jnp.interp(phase, xp, fp)


_angles_rows = exported_jit(_angles)
_load_rows = exported_jit(_load)


def _on_host(profile: Profile, t) -> bool:
    """No tracer among ``t`` and the profile's arrays (a concrete, host-side call)."""
    leaves = jax.tree_util.tree_leaves((profile, t))
    return not any(isinstance(x, jax.core.Tracer) for x in leaves)


def _host_rows(fn, profile: Profile, t):
    """``fn(profile, t)`` for concrete t (...,) in chunks of :data:`ident.core.chunks.CHUNK`
    samples (one compiled program per profile shape); outputs as JAX arrays of t's shape."""
    from ident.core.chunks import map_chunks

    t = np.asarray(t, dtype=np.float64)
    if t.size == 0:
        return fn(profile, t)
    out = map_chunks(lambda x: fn(profile, x), t.reshape(-1))
    return jax.tree_util.tree_map(lambda v: to_device(v.reshape(t.shape + v.shape[1:])), out)


def fit_profile(phase, angles_rad, load_n, n_harmonics: int = 4, period: float = 1.0,
                name: str = "profile") -> Profile:
    """Least-squares Fourier fit of tabulated angles; the load is kept as samples.

    Args:
        phase: (M,) [1] sample phases in [0, 1), strictly increasing.
        angles_rad: (M, 3) [rad] FE, AA, IER at those phases.
        load_n: (M,) [N] axial load.
        n_harmonics: K, number of harmonics (needs 2K + 1 <= M).
        period: [s] cycle period.
    """
    phase = np.asarray(phase, dtype=np.float64)
    y = np.asarray(angles_rad, dtype=np.float64)
    m = phase.shape[0]
    if n_harmonics < 0 or 2 * n_harmonics + 1 > m:
        raise ProfileError(
            f"n_harmonics: {n_harmonics} needs at least {2 * n_harmonics + 1} samples, have {m}"
        )
    k = np.arange(1, n_harmonics + 1)
    ph = 2 * np.pi * phase[:, None] * k
    basis = np.concatenate([np.ones((m, 1)), np.cos(ph), np.sin(ph)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    K = n_harmonics
    return Profile(
        a0=to_device(coef[0]), a=to_device(coef[1:K + 1].T), b=to_device(coef[K + 1:].T),
        load_phase=to_device(phase), load_values=to_device(load_n, np.float64),
        period=float(period), name=name,
    )


_ANGLE_COLS = ("fe", "aa", "ier")
# Plausible bounds for hip gait angles: any |angle| above 3 rad cannot be radians of a gait
# cycle; a whole table of degree angles all below 1 is implausible for a gait cycle.
_RAD_MAX = 3.2
_DEG_MIN_SPAN = 1.0


PROFILE_CSV_MARK = "# hipsim-profile"
"""First line of a profile CSV written by :func:`write_profile_csv`: ``# hipsim-profile
n_harmonics=K period_s=T``. The loader then fits exactly K harmonics (the file's own series),
whatever count the caller asks for, and plays the cycle in T seconds unless the caller gives
a period (a designed excitation is only within the rig's limits at its own period);
``period_s`` is optional (files written before it load at 1 s), and files without the line
load as before."""


def _declared(path: Path, text: str) -> tuple[int | None, float | None]:
    """(n_harmonics, period_s) of the file's ``# hipsim-profile`` line, (None, None) without."""
    first = text.lstrip().splitlines()[0] if text.strip() else ""
    if not first.startswith(PROFILE_CSV_MARK):
        return None, None
    fields = dict(f.split("=", 1) for f in first[len(PROFILE_CSV_MARK):].split() if "=" in f)
    try:
        k = int(fields["n_harmonics"])
    except (KeyError, ValueError):
        raise ProfileError(f"{path}: line 1: expected '{PROFILE_CSV_MARK} n_harmonics=K', got "
                           f"{first!r}") from None
    if k < 0:
        raise ProfileError(f"{path}: line 1: n_harmonics must be >= 0, got {k}")
    period = None
    if "period_s" in fields:
        try:
            period = float(fields["period_s"])
        except ValueError:
            period = math.nan
        if not (math.isfinite(period) and period > 0):
            raise ProfileError(f"{path}: line 1: period_s must be a positive number of "
                               f"seconds, got {fields['period_s']!r}")
    return k, period


def declared_period(path) -> float | None:
    """[s] The cycle period a profile CSV declares (``period_s``), or None.

    Raises:
        ProfileError: an unreadable file or a malformed ``# hipsim-profile`` line.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ProfileError(f"{path}: cannot read ({err.strerror})") from None
    return _declared(path, text)[1]


def _read_table(path: Path):
    try:
        text = path.read_text()
    except OSError as err:
        raise ProfileError(f"{path}: cannot read ({err.strerror})") from None
    lines = [line for line in text.splitlines() if line.strip()]
    if lines and lines[0].startswith(PROFILE_CSV_MARK):
        lines = lines[1:]
    rows = list(csv.reader(lines))
    if not rows:
        raise ProfileError(f"{path}: empty file, expected a header row")
    return [h.strip() for h in rows[0]], rows[1:]


def load_profile_csv(path, n_harmonics: int = 4, period: float | None = None,
                     name: str | None = None) -> Profile:
    """Load a profile CSV (format: docs/model.md) and fit it.

    Args:
        path: the CSV.
        n_harmonics: harmonics fitted to the angles (a file's declared count wins).
        period: [s] cycle period; None: the ``period_s`` the file declares
            (:data:`PROFILE_CSV_MARK`), else 1 s.
        name: the profile's name (default the file's stem).

    Raises:
        ProfileError: naming the file, column and row for missing or unknown columns,
            non-numeric, NaN or infinite values, non-monotonic phase, a duplicate end point
            that does not close the cycle, degrees that look like radians (or the reverse),
            or a negative load.
    """
    path = Path(path)
    header, rows = _read_table(path)
    try:
        declared, declared_t = _declared(path, path.read_text())
    except OSError as err:
        raise ProfileError(f"{path}: cannot read ({err.strerror})") from None
    if declared is not None:
        n_harmonics = declared
    if period is None:
        period = 1.0 if declared_t is None else declared_t
    unit = None
    for u in ("deg", "rad"):
        if all(f"{c}_{u}" in header for c in _ANGLE_COLS):
            unit = u
    if unit is None:
        raise ProfileError(
            f"{path}: expected columns phase, fe_deg, aa_deg, ier_deg, load_n (or *_rad), "
            f"got {header}"
        )
    need = ["phase", *(f"{c}_{unit}" for c in _ANGLE_COLS), "load_n"]
    missing = [c for c in need if c not in header]
    if missing:
        raise ProfileError(f"{path}: missing column(s) {missing}; have {header}")
    extra = [c for c in header if c not in need]
    if extra:
        raise ProfileError(f"{path}: unknown column(s) {extra}; expected exactly {need}")
    idx = [header.index(c) for c in need]
    data = np.empty((len(rows), len(need)))
    for r, row in enumerate(rows):
        if len(row) != len(header):
            raise ProfileError(
                f"{path}: row {r + 2} has {len(row)} fields, header has {len(header)}")
        for j, ci in enumerate(idx):
            try:
                v = float(row[ci])
            except ValueError:
                raise ProfileError(
                    f"{path}: column {need[j]!r}, row {r + 2}: not a number: {row[ci]!r}"
                ) from None
            if not np.isfinite(v):
                raise ProfileError(f"{path}: column {need[j]!r}, row {r + 2}: value is {v}")
            data[r, j] = v
    if data.shape[0] < 3:
        raise ProfileError(f"{path}: need at least 3 samples, got {data.shape[0]}")
    phase = data[:, 0]
    d = np.diff(phase)
    if (d <= 0).any():
        r = int(np.argmax(d <= 0)) + 1
        raise ProfileError(
            f"{path}: column 'phase', row {r + 2}: phase {phase[r]} does not increase "
            f"(previous {phase[r - 1]}); phase must be strictly increasing"
        )
    if phase[0] < 0 or phase[-1] > 1:
        raise ProfileError(f"{path}: column 'phase': values must lie in [0, 1], got "
                           f"{phase[0]}..{phase[-1]}")
    if np.isclose(phase[-1] - phase[0], 1.0):
        # duplicate end point: must close the cycle, then dropped
        if not np.allclose(data[-1, 1:], data[0, 1:], rtol=1e-6, atol=1e-6):
            raise ProfileError(
                f"{path}: row {len(rows) + 1}: end point at phase {phase[-1]} duplicates phase "
                f"{phase[0]} but its values {data[-1, 1:].tolist()} differ from "
                f"{data[0, 1:].tolist()} (the cycle does not close)"
            )
        data = data[:-1]
        phase = data[:, 0]
    ang = data[:, 1:4]
    if unit == "rad":
        bad = np.abs(ang) > _RAD_MAX
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise ProfileError(
                f"{path}: column '{_ANGLE_COLS[c]}_rad', row {r + 2}: {ang[r, c]} is not a "
                f"plausible angle in radians (|angle| > {_RAD_MAX}); are these degrees?"
            )
        ang_rad = ang
    else:
        span = ang.max(axis=0) - ang.min(axis=0)
        if (span < _DEG_MIN_SPAN).all() and np.abs(ang).max() < _DEG_MIN_SPAN:
            raise ProfileError(
                f"{path}: columns *_deg: every angle is below {_DEG_MIN_SPAN} deg in magnitude"
                " (max |angle| "
                f"{np.abs(ang).max():.3g}); these look like radians: rename to *_rad"
            )
        ang_rad = np.deg2rad(ang)
    load = data[:, 4]
    if (load < 0).any():
        r = int(np.argmax(load < 0))
        raise ProfileError(
            f"{path}: column 'load_n', row {r + 2}: negative axial load {load[r]} N "
            "(the hydraulic cylinder only pushes)"
        )
    try:
        return fit_profile(phase - phase[0], ang_rad, load, n_harmonics=n_harmonics,
                           period=period, name=name or path.stem)
    except ProfileError as err:
        raise ProfileError(f"{path}: {err}") from None


def fourier_profile(a0, a, b, load_phase, load_values, period: float = 1.0,
                    name: str = "profile") -> Profile:
    """A :class:`Profile` from Fourier coefficients and load samples (checked).

    Args:
        a0: (3,) [rad] mean FE, AA, IER; a, b: (3, K) [rad] cosine and sine coefficients.
        load_phase: (M,) [1] increasing phases in [0, 1); load_values: (M,) [N] >= 0.
        period: [s] > 0.

    Raises:
        ProfileError: naming the argument whose shape or values are wrong.
    """
    a0, a, b = (np.asarray(x, dtype=np.float64) for x in (a0, a, b))
    ph, ld = np.asarray(load_phase, dtype=np.float64), np.asarray(load_values, np.float64)
    if a0.shape != (3,):
        raise ProfileError(f"a0: expected shape (3,), got {a0.shape}")
    if a.ndim != 2 or a.shape[0] != 3 or b.shape != a.shape:
        raise ProfileError(f"a, b: expected equal shapes (3, K), got {a.shape} and {b.shape}")
    if ph.ndim != 1 or ph.shape != ld.shape or ph.size < 2:
        raise ProfileError(f"load_phase, load_values: expected equal shapes (M,), M >= 2, got "
                           f"{ph.shape} and {ld.shape}")
    for name_, x in (("a0", a0), ("a", a), ("b", b), ("load_phase", ph), ("load_values", ld)):
        if not np.isfinite(x).all():
            raise ProfileError(f"{name_}: non-finite value")
    if ph[0] < 0 or ph[-1] >= 1 or (np.diff(ph) <= 0).any():
        raise ProfileError("load_phase: expected strictly increasing phases in [0, 1)")
    if (ld < 0).any():
        raise ProfileError(f"load_values: negative load {ld.min():g} N (the cylinder only "
                           "pushes)")
    if not (np.isfinite(period) and period > 0):
        raise ProfileError(f"period: expected > 0 s, got {period}")
    return Profile(a0=jnp.asarray(a0), a=jnp.asarray(a), b=jnp.asarray(b),
                   load_phase=jnp.asarray(ph), load_values=jnp.asarray(ld),
                   period=float(period), name=name)


def write_profile_csv(profile: Profile, path, overwrite: bool = False) -> Path:
    """Write ``profile`` as a profile CSV that :func:`load_profile_csv` loads back exactly.

    Rows at the profile's load phases (``phase, fe_rad, aa_rad, ier_rad, load_n``, 17
    significant digits), after the line ``# hipsim-profile n_harmonics=K period_s=T`` so the
    loader fits the same K harmonics and plays the cycle at the same period: the angles come
    back to rounding (at least 2K + 1 rows needed) and the load samples exactly. Written
    atomically (:mod:`ident.core.atomic`).

    Raises:
        ProfileError: fewer load samples than 2K + 1.
        FileExistsError: ``path`` exists and not ``overwrite``.
    """
    from ident.core.atomic import atomic_write_text

    ph = np.asarray(profile.load_phase, dtype=np.float64)
    k = profile.n_harmonics
    if ph.size < 2 * k + 1:
        raise ProfileError(f"profile {profile.name!r}: {ph.size} load samples cannot carry "
                           f"{k} harmonics (need at least {2 * k + 1})")
    q, _, _ = profile.angles(jnp.asarray(ph * profile.period))
    q = np.asarray(q)
    ld = np.asarray(profile.load_values, dtype=np.float64)
    lines = [f"{PROFILE_CSV_MARK} n_harmonics={k} period_s={float(profile.period)!r}",
             "phase,fe_rad,aa_rad,ier_rad,load_n"]
    lines += [",".join(f"{v:.17g}" for v in (ph[i], *q[i], ld[i])) for i in range(ph.size)]
    return atomic_write_text(path, "\n".join(lines) + "\n", overwrite=overwrite)


def iso14242_walking(n_harmonics: int = 4, period: float = 1.0) -> Profile:
    """The shipped ISO 14242-1 walking profile (``datasets/iso14242_walking.csv``)."""
    return load_profile_csv(dataset_path("iso14242_walking.csv"), n_harmonics, period,
                            name="iso14242-walking")


def sinusoid_profile(period: float = 1.0, n_load: int = 100) -> Profile:
    """Pure sinusoids over the ISO ranges: FE -18..25 deg, AA -4..7 deg, IER -10..2 deg.

    FE = 3.5 + 21.5 sin(2 pi t/T), AA = 1.5 + 5.5 cos(2 pi t/T), IER = -4 - 6 sin(4 pi t/T)
    (IER at twice the frequency, so the three axes are not collinear in time) [deg];
    load = 1650 - 1350 cos(2 pi t/T) [N] (300..3000 N), sampled at ``n_load`` phases.
    """
    deg = np.pi / 180
    # on the host (the same float64 products; eager device ops compiled four small programs)
    a0 = np.asarray([3.5, 1.5, -4.0]) * deg
    a = np.asarray([[0.0, 0.0], [5.5, 0.0], [0.0, 0.0]]) * deg
    b = np.asarray([[21.5, 0.0], [0.0, 0.0], [0.0, -6.0]]) * deg
    ph = np.arange(n_load) / n_load
    load = 1650.0 - 1350.0 * np.cos(2 * np.pi * ph)
    return Profile(a0=to_device(a0), a=to_device(a), b=to_device(b), load_phase=to_device(ph),
                   load_values=to_device(load), period=float(period), name="sinusoid")


BUILTIN_PROFILES = {
    "iso14242-walking": iso14242_walking,
    "iso14242-walking-swing70n": lambda n_harmonics=4, period=1.0: load_profile_csv(
        dataset_path("iso14242_walking_leeds_swing70N.csv"), n_harmonics, period,
        name="iso14242-walking-swing70n"),
    "sinusoid": lambda n_harmonics=4, period=1.0: sinusoid_profile(period),
}


def builtin_profile(name_or_path: str, n_harmonics: int = 4,
                    period: float | None = None) -> Profile:
    """A built-in profile by name (``BUILTIN_PROFILES``) or a user CSV by path.

    ``period`` [s]: None plays a built-in in 1 s and a CSV at the period it declares
    (:func:`load_profile_csv`).
    """
    if name_or_path in BUILTIN_PROFILES:
        return BUILTIN_PROFILES[name_or_path](n_harmonics=n_harmonics,
                                              period=1.0 if period is None else period)
    p = Path(name_or_path)
    if p.suffix.lower() == ".csv" or p.exists():
        return load_profile_csv(p, n_harmonics, period)
    raise ProfileError(
        f"profile {name_or_path!r}: not a built-in ({sorted(BUILTIN_PROFILES)}) nor a CSV file"
    )
