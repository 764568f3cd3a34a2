"""Forward kinematics: slider displacements (or screw angles) -> gait angles, by Newton.

The map q -> L_1(q) has no closed-form inverse. Newton's method on
f(q) = L_1(q) - L_target with the analytic Jacobian dL/dq = J G converges quadratically
from a start inside the same assembly mode; each sample returns a result code instead of a
silently wrong answer.
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from ident.core.aot import exported_jit
from ident.core.linalg3 import det3, solve3
from ident.model.leg_kinematics import kinematics
from ident.model.params import Params

__all__ = [
    "FKResult",
    "FKCode",
    "forward_kinematics",
]


class FKCode(IntEnum):
    """Per-sample result code of :func:`forward_kinematics`; ``code.message`` in words.

    The integer values are stored in logs and compared by tests: they do not change.
    """

    CONVERGED = (0, "converged")
    MAX_ITER = (1, "not converged within the iteration limit")
    SINGULAR = (2, "singular Jacobian (det dL/dq ~ 0)")
    OUTSIDE = (3, "iterate left the workspace (eq. 2 has no real solution) or the gait-angle"
                  " domain |q| <= q_bound")

    def __new__(cls, value: int, message: str):
        obj = int.__new__(cls, value)
        obj._value_ = value
        obj.message = message
        return obj

    @classmethod
    def describe(cls, code: int) -> str:
        """The message of an integer code, or ``"unknown code"`` for any other value."""
        try:
            return cls(int(code)).message
        except ValueError:
            return "unknown code"


class FKResult(NamedTuple):
    """Forward kinematics result.

    Attributes:
        q: (..., 3) gait angles [rad] (the last iterate where not converged).
        code: (...,) int32 result code (the values of :class:`FKCode`).
        iterations: (...,) int32 Newton iterations used.
        residual: (...,) [m] max |L_1(q) - L_target| at the returned q.
    """

    q: jax.Array
    code: jax.Array
    iterations: jax.Array
    residual: jax.Array


def _fk_single(params, L_target, q0, tol, max_iter, max_step, q_bound):
    def resid(q):
        z = jnp.zeros(3)
        k = kinematics(params, q, z, z)
        return k.L[0] - L_target, k.J @ k.G, jnp.min(k.radicand)

    def cond(state):
        q, it, code, res = state
        return (code < 0) & (it < max_iter)

    def body(state):
        q, it, code, _ = state
        f, A, rad = resid(q)
        res = jnp.max(jnp.abs(f))
        scale = jnp.max(jnp.abs(A))
        singular = jnp.abs(det3(A)) < 1e-12 * scale**3
        dq = -solve3(jnp.where(singular, jnp.eye(3), A), f)
        n = jnp.max(jnp.abs(dq))
        dq = dq * jnp.minimum(1.0, max_step / jnp.maximum(n, 1e-300))
        outside = (rad < 0) | (jnp.max(jnp.abs(q)) > q_bound)
        new_code = jnp.where(
            outside, int(FKCode.OUTSIDE),
            jnp.where(res < tol, int(FKCode.CONVERGED),
                      jnp.where(singular, int(FKCode.SINGULAR), -1)),
        ).astype(jnp.int32)
        # the converged iterate takes its last (tiny) step too: it is free accuracy
        q_new = jnp.where((new_code < 0) | (new_code == int(FKCode.CONVERGED)), q + dq, q)
        return q_new, it + (new_code < 0).astype(jnp.int32), new_code, res

    init = (q0, jnp.int32(0), jnp.int32(-1), jnp.asarray(jnp.inf))
    q, it, code, _ = lax.while_loop(cond, body, init)
    code = jnp.where(code < 0, int(FKCode.MAX_ITER), code).astype(jnp.int32)
    f, _, _ = resid(q)
    return FKResult(q, code, it, jnp.max(jnp.abs(f)))


@exported_jit
def _fk_batched(params, L_target, q0, tol, max_iter, max_step, q_bound):
    shape = L_target.shape[:-1]
    Lf = L_target.reshape(-1, 3)
    qf = jnp.broadcast_to(q0, L_target.shape).reshape(-1, 3)
    out = jax.vmap(_fk_single, in_axes=(None, 0, 0, None, None, None, None))(
        params, Lf, qf, tol, max_iter, max_step, q_bound
    )
    return FKResult(
        out.q.reshape(shape + (3,)), out.code.reshape(shape), out.iterations.reshape(shape),
        out.residual.reshape(shape),
    )


def forward_kinematics(
    params: Params, L1, q0=None, tol: float = 1e-12, max_iter: int = 30,
    max_step: float = 0.2, q_bound: float = 1.5,
) -> FKResult:
    """Gait angles from platform-1 slider displacements.

    Args:
        params: manipulator parameters.
        L1: (..., 3) [m] slider displacements L_1i of platform 1 (use
            :func:`ident.model.transmission.slider_heights` for screw angles).
        q0: (..., 3) [rad] start (broadcast against L1); zeros (the home pose) if None.
        tol: [m] convergence tolerance on max |L_1(q) - L1| (1e-12 m: float64 round-off of
            a ~0.6 m displacement is ~1e-16 m, so this is reachable yet far below any sensor).
        max_iter: Newton iteration limit.
        max_step: [rad] largest change of any angle per iteration (a guard, not a damping:
            near the solution steps are far smaller).
        q_bound: [rad] an iterate with any |angle| above this has left the gait-angle domain
            (another assembly mode lies beyond it); reported as code 3. Default 1.5 rad
            (86 deg), far outside every gait profile.

    Returns:
        :class:`FKResult` with ``q``, ``code`` (:class:`FKCode` values: CONVERGED,
        MAX_ITER, SINGULAR, OUTSIDE), ``iterations`` and ``residual``.
    """
    L1 = jnp.asarray(L1, dtype=jnp.float64)
    if L1.ndim == 0 or L1.shape[-1] != 3:
        raise ValueError(f"L1: expected shape (..., 3), got {L1.shape}")
    q0 = jnp.zeros(3) if q0 is None else jnp.asarray(q0, dtype=jnp.float64)
    if q0.shape[-1:] != (3,):
        raise ValueError(f"q0: expected shape (..., 3), got {q0.shape}")
    return _fk_batched(*_fk_args(params, L1, q0, tol, max_iter, max_step, q_bound))


def _fk_args(params, L1, q0, tol, max_iter, max_step, q_bound) -> tuple:
    """:func:`_fk_batched`'s arguments as :func:`forward_kinematics` passes them (one place,
    so that :func:`warm_forward_kinematics` compiles the very signature the calls use)."""
    return (params, L1, q0, jnp.asarray(tol), jnp.asarray(max_iter, jnp.int32),
            jnp.asarray(max_step), jnp.asarray(q_bound))


def warm_forward_kinematics(params: Params, n_rows: int, tol: float = 1e-12,
                            max_iter: int = 30, max_step: float = 0.2,
                            q_bound: float = 1.5) -> bool:
    """Compile the program that :func:`forward_kinematics` runs on (n_rows, 3) slider
    displacements and starts (its keywords, with its defaults), without running it
    (``ident.core.aot``'s ``warm``). Returns whether it compiled here."""
    rows = jnp.zeros((n_rows, 3), dtype=jnp.float64)
    return _fk_batched.warm(*_fk_args(params, rows, rows, tol, max_iter, max_step, q_bound))
