"""Test configuration: float64 everywhere, a seeded key, warnings are errors (pyproject)."""

import atexit
import os
import shutil
import tempfile

import jax
import pytest

import ident  # before any test computes: hipsim's JAX settings (ident.core.runtime)
from ident.core.runtime import enable_compile_cache

# One persistent XLA compile cache per test session, in a fresh temporary folder: the xdist
# workers, the in-process tests and the hipsim subprocesses the tests start share the
# programs compiled in this session (the output-error rollouts and closed loops recur across
# test modules), and nothing comes from an earlier run or from ~/.cache, so the suite stays
# hermetic. The process that creates the folder (the xdist controller, or pytest without
# xdist) removes it at exit; workers inherit it through the environment.
_SESSION_CACHE = "HIPSIM_TEST_SESSION_CACHE"
if _SESSION_CACHE not in os.environ:
    os.environ[_SESSION_CACHE] = tempfile.mkdtemp(prefix="hipsim-test-xla-")
    atexit.register(shutil.rmtree, os.environ[_SESSION_CACHE], True)
os.environ.setdefault("HIPSIM_COMPILE_CACHE", os.environ[_SESSION_CACHE])
enable_compile_cache()


@pytest.fixture
def key():
    return jax.random.PRNGKey(0)


@pytest.fixture(scope="session")
def params():
    return ident.default_params()


@pytest.fixture(scope="session")
def iso():
    return ident.iso14242_walking()
