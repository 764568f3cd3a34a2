"""Explicit 3x3 linear algebra (adjugate formulas) and XLA:CPU-friendly elementwise helpers.

Array functions act on the last two axes and broadcast over leading ones; the component-form
helpers (:func:`tcross`, :func:`tdot`, :func:`sincos`, :func:`fuse_outputs`,
:func:`broadcast_constants`) serve the hot paths. See docs/model.md, section "Numerics".

JAX versions. :func:`fuse_outputs` and :func:`broadcast_constants` are two custom primitives,
which need JAX's primitive-extension interface (``jax.extend.core.Primitive`` and the rule
tables of ``jax.interpreters.ad``, ``batching``, ``mlir``), an interface JAX does not promise
to keep. Both are identities, so they only change speed and program size, never values:
where that interface is missing or refuses the registration, :data:`CUSTOM_PRIMITIVES` is
False and both fall back to :func:`fuse_outputs_reference` /
:func:`broadcast_constants_reference` (plain broadcasts, every JAX transformation by
construction). pyproject bounds ``jax`` below the next minor release after the one the tests
ran on (``tests/core/test_linalg3_versions.py`` checks both paths against each other).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

try:  # JAX's primitive-extension interface (see the module docstring)
    from jax.extend.core import Primitive
    from jax.interpreters import ad, batching, mlir

    _EXTENSION_API = all(hasattr(m, a) for m, a in (
        (ad, "Zero"), (ad, "primitive_jvps"), (ad, "primitive_transposes"),
        (batching, "primitive_batchers"), (mlir, "register_lowering"), (mlir, "lower_fun")))
except ImportError:  # pragma: no cover - depends on the JAX version
    _EXTENSION_API = False

__all__ = [
    "det3", "adj3", "inv3", "solve3", "cross", "skew", "matmul", "matvec",
    "tcross", "tdot", "sincos", "fuse_outputs", "broadcast_constants",
    "fuse_outputs_reference", "broadcast_constants_reference", "CUSTOM_PRIMITIVES",
]


def det3(a):
    """Determinant of ``a`` with shape (..., 3, 3)."""
    return (
        a[..., 0, 0] * (a[..., 1, 1] * a[..., 2, 2] - a[..., 1, 2] * a[..., 2, 1])
        - a[..., 0, 1] * (a[..., 1, 0] * a[..., 2, 2] - a[..., 1, 2] * a[..., 2, 0])
        + a[..., 0, 2] * (a[..., 1, 0] * a[..., 2, 1] - a[..., 1, 1] * a[..., 2, 0])
    )


def adj3(a):
    """Adjugate (transpose of the cofactor matrix) of ``a`` (..., 3, 3): a @ adj = det I."""
    c00 = a[..., 1, 1] * a[..., 2, 2] - a[..., 1, 2] * a[..., 2, 1]
    c01 = a[..., 0, 2] * a[..., 2, 1] - a[..., 0, 1] * a[..., 2, 2]
    c02 = a[..., 0, 1] * a[..., 1, 2] - a[..., 0, 2] * a[..., 1, 1]
    c10 = a[..., 1, 2] * a[..., 2, 0] - a[..., 1, 0] * a[..., 2, 2]
    c11 = a[..., 0, 0] * a[..., 2, 2] - a[..., 0, 2] * a[..., 2, 0]
    c12 = a[..., 0, 2] * a[..., 1, 0] - a[..., 0, 0] * a[..., 1, 2]
    c20 = a[..., 1, 0] * a[..., 2, 1] - a[..., 1, 1] * a[..., 2, 0]
    c21 = a[..., 0, 1] * a[..., 2, 0] - a[..., 0, 0] * a[..., 2, 1]
    c22 = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    row0 = jnp.stack([c00, c01, c02], axis=-1)
    row1 = jnp.stack([c10, c11, c12], axis=-1)
    row2 = jnp.stack([c20, c21, c22], axis=-1)
    return jnp.stack([row0, row1, row2], axis=-2)


def inv3(a):
    """Inverse of ``a`` (..., 3, 3). Singular input gives inf/nan: check ``det3`` first."""
    return adj3(a) / det3(a)[..., None, None]


def solve3(a, b):
    """Solve ``a x = b`` for ``a`` (..., 3, 3) and ``b`` (..., 3)."""
    return matvec(adj3(a), b) / det3(a)[..., None]


def cross(u, v):
    """Cross product over the last axis (explicit, fuses better than ``jnp.cross``)."""
    return jnp.stack(
        [
            u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
            u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
            u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0],
        ],
        axis=-1,
    )


def skew(u):
    """Antisymmetric matrix [u]x with [u]x v = u x v, shape (..., 3, 3)."""
    z = jnp.zeros_like(u[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -u[..., 2], u[..., 1]], axis=-1),
            jnp.stack([u[..., 2], z, -u[..., 0]], axis=-1),
            jnp.stack([-u[..., 1], u[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def matmul(a, b):
    """a @ b over the last two axes by broadcast multiply-sum.

    XLA's CPU backend lowers batched tiny ``dot`` ops to separate, slow kernels; this form
    fuses with the surrounding elementwise code.
    """
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def matvec(a, v):
    """a @ v for a (..., m, n) and v (..., n) by broadcast multiply-sum (see :func:`matmul`)."""
    return jnp.sum(a * v[..., None, :], axis=-1)


def tcross(u, v):
    """Cross product of component-form vectors: u, v tuples (x, y, z) of arrays."""
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def tdot(u, v):
    """Dot product of component-form vectors (tuples of 3 arrays)."""
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


# Cody-Waite split of pi/2 (33 + 33 + 53 bits; fdlibm's __ieee754_rem_pio2 constants) and
# fdlibm's minimax kernels for sin and cos on [-pi/4, pi/4] (k_sin.c, k_cos.c).
_TWO_OVER_PI = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_S1, _S2, _S3, _S4, _S5, _S6 = (
    -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
    2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10,
)
_C1, _C2, _C3, _C4, _C5, _C6 = (
    4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
    -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11,
)


@jax.custom_jvp
def sincos(x):
    """(sin x, cos x) for float64 x [rad] of any shape, by polynomials that vectorise.

    Range reduction x = k pi/2 + r with a three-part Cody-Waite split, then fdlibm's
    kernels on |r| <= pi/4. Accuracy: within a few ulp of the correctly rounded values for
    moderate |x|; for very large |x| the reduction loses accuracy (gait angles are below
    pi). NaN and inf give NaN. Derivative: exactly (cos x, -sin x) of the computed values
    (custom JVP).
    """
    x = jnp.asarray(x)
    k = jnp.round(x * _TWO_OVER_PI)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    s = r + (z * r) * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    pc = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    c = w + (((1.0 - w) - hz) + z * pc)
    n = k - 4.0 * jnp.floor(0.25 * k)  # quadrant 0..3
    odd = (n == 1.0) | (n == 3.0)
    sin_ = jnp.where(odd, c, s)
    cos_ = jnp.where(odd, s, c)
    return jnp.where(n >= 2.0, -sin_, sin_), jnp.where((n == 1.0) | (n == 2.0), -cos_, cos_)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)


def _add_pairs(a, b):
    return tuple(x + y for x, y in zip(a, b, strict=True))


def _fuse_lowered(*xs):
    """The lowering of :func:`fuse_outputs`: pad each x with a zero, one variadic sum."""
    padded = tuple(jnp.stack([x, jnp.zeros_like(x)], axis=-1) for x in xs)
    inits = tuple(jnp.zeros((), x.dtype) for x in xs)
    return list(lax.reduce(padded, inits, _add_pairs, (xs[0].ndim,)))


def _bind_nonzero(prim, vals):
    """prim applied to the non-zero (tangent or cotangent) values; symbolic zeros pass."""
    idx = [i for i, v in enumerate(vals) if type(v) is not ad.Zero]
    out = list(vals)
    if idx:
        for i, v in zip(idx, prim.bind(*(vals[i] for i in idx)), strict=True):
            out[i] = v
    return out


def _batched_front(args, dims):
    """vmap helper: every argument with its batch axis first (unbatched ones broadcast)."""
    size = next(a.shape[d] for a, d in zip(args, dims, strict=True) if d is not None)
    return [jnp.broadcast_to(a, (size,) + a.shape) if d is None else jnp.moveaxis(a, d, 0)
            for a, d in zip(args, dims, strict=True)]


# Two linear primitives, both the identity. ``_fuse_p`` lowers to one variadic reduce (one
# loop, each value written once); ``_bcast_p`` lowers to nothing (its values fuse into their
# consumers). Their JVPs apply the same primitive to the non-zero tangents (forward mode gets
# the same single loop, and symbolic zeros stay zeros); their transposes apply ``_fuse_p`` to
# the non-zero cotangents (reverse mode works, a variadic reduce has no transpose rule of its
# own, and the cotangents of broadcast constants come out of one loop).
def _register(prim, lowering):
    prim.multiple_results = True
    prim.def_impl(lambda *xs: list(xs))
    prim.def_abstract_eval(lambda *avals: list(avals))
    mlir.register_lowering(prim, mlir.lower_fun(lowering, multiple_results=True))
    ad.primitive_jvps[prim] = lambda primals, tangents: (
        prim.bind(*primals), _bind_nonzero(prim, tangents))
    ad.primitive_transposes[prim] = lambda cts, *args: _bind_nonzero(_fuse_p, cts)
    batching.primitive_batchers[prim] = lambda args, dims: (
        prim.bind(*_batched_front(args, dims)), [0] * len(args))


def fuse_outputs_reference(*xs):
    """:func:`fuse_outputs` without the custom primitive: the inputs broadcast to their common
    shape, as a tuple (the same values; XLA may then recompute shared subexpressions)."""
    arrays = [jnp.asarray(x) for x in xs]
    shape = jnp.broadcast_shapes(*(x.shape for x in arrays))
    return tuple(jnp.broadcast_to(x, shape) for x in arrays)


def broadcast_constants_reference(shape, *xs):
    """:func:`broadcast_constants` without the custom primitive: plain broadcasts to ``shape``."""
    return tuple(jnp.broadcast_to(jnp.asarray(x), shape) for x in xs)


CUSTOM_PRIMITIVES = False
"""True when :func:`fuse_outputs` and :func:`broadcast_constants` use the custom primitives;
False when this JAX lacks the interface (then they are the ``*_reference`` forms)."""
if _EXTENSION_API:
    try:
        _fuse_p = Primitive("fuse_outputs")
        _bcast_p = Primitive("broadcast_constants")
        _register(_fuse_p, _fuse_lowered)
        _register(_bcast_p, lambda *xs: list(xs))
        CUSTOM_PRIMITIVES = True
    except (AttributeError, TypeError):  # pragma: no cover - depends on the JAX version
        CUSTOM_PRIMITIVES = False


def broadcast_constants(shape, *xs):
    """Scalars (parameters, constants derived from them) broadcast to the batch ``shape``.

    Forward: plain broadcasts, which XLA fuses into their consumers for free. Reverse
    mode: the cotangents of all of them (per sample, before the sum over the batch that
    gives a parameter's gradient) are computed in one loop and materialised, instead of
    XLA recomputing the whole backward pass once per parameter inside each sum (a smaller
    program and a shorter compile for ``jax.grad`` of a torque loss).
    """
    if not CUSTOM_PRIMITIVES:
        return broadcast_constants_reference(shape, *xs)
    return tuple(_bcast_p.bind(*(jnp.broadcast_to(jnp.asarray(x), shape) for x in xs)))


def fuse_outputs(*xs):
    """Identity on arrays of one broadcast shape, computed by XLA:CPU in a single loop.

    Returns the inputs (broadcast to their common shape) as a tuple. Under jit each is
    padded with a zero along a new axis and the tuple is summed over that axis by one
    variadic reduce: x + 0 = x exactly (up to the sign of a zero), and XLA emits a single
    loop that computes all the inputs, sharing their common subexpressions, and writes each
    to memory once. Use it (a) for the several outputs of a hot function, (b) to
    materialise values that many later computations read (XLA would otherwise recompute
    them in every consumer loop). A linear primitive: jit, vmap, jvp, vjp and higher
    derivatives all work (tangents and cotangents pass through it too).
    """
    if not CUSTOM_PRIMITIVES:
        return fuse_outputs_reference(*xs)
    arrays = [jnp.asarray(x) for x in xs]
    shape = jnp.broadcast_shapes(*(x.shape for x in arrays))
    return tuple(_fuse_p.bind(*(jnp.broadcast_to(x, shape) for x in arrays)))
