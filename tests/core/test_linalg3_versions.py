"""linalg3's custom primitives: bounded JAX versions, and the same values as the plain path.

``fuse_outputs`` / ``broadcast_constants`` use JAX's primitive-extension interface; where it
is missing they fall back to the ``*_reference`` forms (ident/core/linalg3.py). Both must give
identical values and derivatives, so the fallback is a speed change only.
"""

import re
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from packaging.specifiers import SpecifierSet
from packaging.version import Version

import ident  # noqa: F401  (float64)
from ident.core import linalg3 as L

ROOT = Path(__file__).resolve().parents[2]


def _spec(name: str) -> SpecifierSet:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (line,) = [d for d in deps if re.match(rf"{name}\s*[<>=!~]", d)]
    return SpecifierSet(line[len(name):].split(";")[0].strip())


def test_jax_versions_are_bounded_and_include_the_tested_one():
    for name, installed in (("jax", jax.__version__), ("jaxlib", jax.lib.__version__)):
        spec = _spec(name)
        assert any(s.operator in ("<", "<=", "~=", "==") for s in spec), f"{name}: no upper bound"
        assert Version(installed) in spec, f"{name} {installed} outside {spec}"


def test_the_installed_jax_takes_the_custom_primitives():
    # this JAX (inside the bound) has the interface; a False here means the fallback is used
    assert L.CUSTOM_PRIMITIVES


def _f(fuse, bcast, p, x):
    a, b = bcast(x.shape, p[0], p[1])
    u, v = fuse(jnp.sin(x) * a, x * x + b)
    return jnp.sum(u * v)


def test_custom_primitives_equal_the_reference_path():
    x = jnp.linspace(-1.0, 2.0, 7)
    p = jnp.array([0.3, -1.7])
    fast = jax.jit(lambda p, x: _f(L.fuse_outputs, L.broadcast_constants, p, x))
    ref = jax.jit(lambda p, x: _f(L.fuse_outputs_reference, L.broadcast_constants_reference,
                                  p, x))
    # x + 0 = x exactly: the values and every derivative agree to the last bit or a rounding
    # of the sum order (1e-14 relative)
    np.testing.assert_allclose(fast(p, x), ref(p, x), rtol=1e-14)
    np.testing.assert_allclose(jax.grad(fast)(p, x), jax.grad(ref)(p, x), rtol=1e-14)
    t = jnp.array([1.0, 0.5])
    np.testing.assert_allclose(jax.jvp(lambda q: fast(q, x), (p,), (t,))[1],
                               jax.jvp(lambda q: ref(q, x), (p,), (t,))[1], rtol=1e-14)
    xs = jnp.stack([x, 2 * x])
    np.testing.assert_allclose(jax.vmap(lambda xx: fast(p, xx))(xs),
                               jax.vmap(lambda xx: ref(p, xx))(xs), rtol=1e-14)
    np.testing.assert_allclose(jax.hessian(fast)(p, x), jax.hessian(ref)(p, x), rtol=1e-12,
                               atol=1e-14)
