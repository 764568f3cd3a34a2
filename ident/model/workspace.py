"""Workspace and singularity checks, and the checked inverse-kinematics entry point.

The J_a and J_b singularities (paper section 3.3) with dimensionless margins. See
docs/model.md, section "ident.model.workspace", and docs/conventions.md.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.aot import exported_jit
from ident.core.errors import HipsimInputError
from ident.model.leg_kinematics import KinematicsResult, kinematics
from ident.model.params import Params

__all__ = [
    "WorkspaceError",
    "WorkspaceReport",
    "check_workspace",
    "inverse_kinematics",
    "singularity_margins",
    "DEFAULT_A_MARGIN",
    "DEFAULT_B_MARGIN",
]

DEFAULT_A_MARGIN = 0.1  # lever within ~84 deg of vertical
DEFAULT_B_MARGIN = 0.02


class WorkspaceError(HipsimInputError):
    """A pose or trajectory leaves the workspace or comes too close to a singularity."""


@dataclasses.dataclass(frozen=True)
class WorkspaceReport:
    """Worst margins over a trajectory (host-side numpy values).

    Attributes:
        min_radicand: [m^2] smallest l^2 - d^2 of eq. 2 over samples and legs.
        min_a_margin: [1] smallest e_ji . e_i; ``a_sample``, ``a_leg`` where it occurs.
        min_b_margin: [1] smallest |det J_b| / (e^2 l); ``b_sample`` where it occurs.
        ok: no sample outside the workspace and both margins above their thresholds.
        message: what is wrong, where ("" when ok).
    """

    min_radicand: float
    min_a_margin: float
    a_sample: int
    a_leg: int
    min_b_margin: float
    b_sample: int
    ok: bool
    message: str


def singularity_margins(params: Params, k: KinematicsResult):
    """(a_margin (..., 3), b_margin (...,)) dimensionless, from a kinematics result."""
    a = k.e_lever[..., 2]
    b = jnp.abs(k.det_Jb) / (params.platform_radius**2 * params.lever_length)
    return a, b


def is_concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def workspace_report(params, k, a_margin, b_margin, what="trajectory") -> WorkspaceReport:
    rad = np.asarray(k.radicand).reshape(-1, 3)
    # singularity_margins on the host (device ops here compiled a program per shape)
    a = np.asarray(k.e_lever)[..., 2].reshape(-1, 3)
    b = (np.abs(np.asarray(k.det_Jb)) / (float(params.platform_radius) ** 2
                                         * float(params.lever_length))).reshape(-1)
    if rad.shape[0] == 0:
        return WorkspaceReport(np.inf, 1.0, -1, -1, np.inf, -1, True, "")
    a_eff = np.where(rad < 0, -1.0, a)
    ia = int(np.argmin(a_eff))
    sa, la = divmod(ia, 3)
    sb = int(np.argmin(b))
    msg = ""
    if rad.min() < 0:
        s, leg = divmod(int(np.argmin(rad)), 3)
        msg = (
            f"{what} leaves the workspace at sample {s}, leg {leg + 1}: "
            f"l^2 - d^2 = {rad[s, leg]:.3e} m^2 < 0 (eq. 2 has no real solution)"
        )
    elif a[sa, la] < a_margin:
        msg = (
            f"{what} comes within the J_a singularity margin at sample {sa}, leg {la + 1}: "
            f"e.e_i = {a[sa, la]:.4f} < {a_margin} (lever nearly horizontal)"
        )
    elif b[sb] < b_margin:
        msg = (
            f"{what} comes within the J_b singularity margin at sample {sb} (all legs): "
            f"|det J_b|/(e^2 l) = {b[sb]:.4e} < {b_margin}"
        )
    return WorkspaceReport(
        min_radicand=float(rad.min()), min_a_margin=float(a_eff[sa, la]), a_sample=sa,
        a_leg=la, min_b_margin=float(b[sb]), b_sample=sb, ok=(msg == ""), message=msg,
    )


_kin_jit = jax.jit(kinematics)


class _Margins(NamedTuple):
    radicand: jax.Array
    e_lever: jax.Array
    det_Jb: jax.Array


@exported_jit
def _margin_rows(params: Params, q):
    z = jnp.zeros_like(q)
    k = kinematics(params, q, z, z)
    return _Margins(k.radicand, k.e_lever, k.det_Jb)


def check_workspace(
    params: Params, q, a_margin: float = DEFAULT_A_MARGIN, b_margin: float = DEFAULT_B_MARGIN,
    what: str = "trajectory",
) -> WorkspaceReport:
    """Check gait angles ``q`` (..., 3) [rad] against the workspace and singularity margins.

    Returns the report (never raises); use ``report.ok`` / ``report.message``.
    """
    from ident.core.chunks import map_chunks

    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (3,):
        raise ValueError(f"check_workspace: q: expected shape (..., 3) [rad], got {q.shape}")
    rows = q.reshape(-1, 3)
    if rows.shape[0] == 0:
        return WorkspaceReport(np.inf, 1.0, -1, -1, np.inf, -1, True, "")
    # fixed-size chunks: one compiled program for every trajectory length
    k = map_chunks(lambda x: _margin_rows(params, x), rows)
    return workspace_report(params, k, a_margin, b_margin, what)


def _validate_state(name, x):
    x = jnp.asarray(x, dtype=jnp.float64)
    if x.ndim == 0 or x.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (..., 3) (FE, AA, IER), got {x.shape}")
    if is_concrete(x):
        bad = ~np.isfinite(np.asarray(x))
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"{name}: non-finite value {np.asarray(x)[idx]} at index {idx}"
            )
    return x


def inverse_kinematics(
    params: Params, q, qd=None, qdd=None, a_margin: float = 0.0, b_margin: float = 0.0
) -> KinematicsResult:
    """Inverse kinematics of both platforms, checked.

    Args:
        params: manipulator parameters.
        q: (..., 3) gait angles FE, AA, IER [rad].
        qd: (..., 3) gait rates [rad/s] (zeros if None).
        qdd: (..., 3) gait accelerations [rad/s^2] (zeros if None).
        a_margin, b_margin: singularity margins below which a concrete input is rejected
            (default 0: only poses outside the workspace or exactly singular are rejected).

    Returns:
        :class:`KinematicsResult` with ``L`` (..., 2, 3) [m], ``Ld``, ``Ldd`` (..., 3),
        ``J`` (..., 3, 3) and the lever motion.

    Raises:
        ValueError: wrong shapes or non-finite inputs.
        WorkspaceError: with concrete inputs, a sample outside the workspace or within a
            margin of a singularity (the message names sample, leg and margin). Under
            ``jit``/``vmap`` tracing no check is possible; the result's ``radicand`` then
            flags such samples (the square root is clamped, never NaN).
    """
    q = _validate_state("q", q)
    qd = jnp.zeros_like(q) if qd is None else _validate_state("qd", qd)
    qdd = jnp.zeros_like(q) if qdd is None else _validate_state("qdd", qdd)
    try:
        q, qd, qdd = jnp.broadcast_arrays(q, qd, qdd)
    except ValueError as err:
        raise ValueError(f"q, qd, qdd: shapes do not broadcast ({err})") from None
    if not is_concrete(q, qd, qdd):
        return kinematics(params, q, qd, qdd)
    k = _kin_jit(params, q, qd, qdd)
    rep = workspace_report(params, k, a_margin, b_margin)
    if not rep.ok:
        raise WorkspaceError(rep.message)
    return k
