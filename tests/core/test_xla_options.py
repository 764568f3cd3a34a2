"""ident.xla_options: the XLA:CPU small-loop threshold hipsim sets, and that it takes effect."""

import os

import jax
import jax.numpy as jnp
import pytest

from ident.core.xla_options import (
    DEFAULT_SMALL_LOOP_BYTES,
    ENV_SMALL_LOOPS,
    SMALL_LOOP_OPTION,
    configure_small_loops,
    small_loop_flags,
    small_loop_threshold,
)

OPT = f"--xla_backend_extra_options={SMALL_LOOP_OPTION}"


def test_small_loop_flags_adds_or_appends():
    assert small_loop_flags("", 5) == f"{OPT}=5"
    assert small_loop_flags("--xla_foo=1", 5) == f"--xla_foo=1 {OPT}=5"
    # an existing extra-options list is extended, the flags around it kept in place
    assert (small_loop_flags("--a=1 --xla_backend_extra_options=k=v --b=2", 7)
            == f"--a=1 --xla_backend_extra_options=k=v,{SMALL_LOOP_OPTION}=7 --b=2")
    assert small_loop_flags("--xla_backend_extra_options=", 7) == f"{OPT}=7"
    with pytest.raises(ValueError, match=SMALL_LOOP_OPTION):
        small_loop_flags("", -1)


def test_threshold_from_the_environment():
    assert small_loop_threshold({}) == DEFAULT_SMALL_LOOP_BYTES
    assert small_loop_threshold({ENV_SMALL_LOOPS: "off"}) is None
    assert small_loop_threshold({ENV_SMALL_LOOPS: " OFF "}) is None
    assert small_loop_threshold({ENV_SMALL_LOOPS: "0"}) == 0
    assert small_loop_threshold({ENV_SMALL_LOOPS: "5000"}) == 5000
    for bad in ("-3", "1e5", "lots", ""):
        with pytest.raises(ValueError, match=ENV_SMALL_LOOPS):
            small_loop_threshold({ENV_SMALL_LOOPS: bad})


def test_configure_writes_once_and_respects_the_user():
    env = {"XLA_FLAGS": "--xla_foo=1"}
    assert configure_small_loops(env) == DEFAULT_SMALL_LOOP_BYTES
    assert env["XLA_FLAGS"] == f"--xla_foo=1 {OPT}={DEFAULT_SMALL_LOOP_BYTES}"
    before = env["XLA_FLAGS"]
    assert configure_small_loops(env) is None and env["XLA_FLAGS"] == before  # idempotent
    env = {"XLA_FLAGS": f"{OPT}=0"}  # the user's own choice stays
    assert configure_small_loops(env) is None and env["XLA_FLAGS"] == f"{OPT}=0"
    env = {ENV_SMALL_LOOPS: "off"}
    assert configure_small_loops(env) is None and "XLA_FLAGS" not in env
    env = {ENV_SMALL_LOOPS: "123"}
    assert configure_small_loops(env) == 123 and env["XLA_FLAGS"] == f"{OPT}=123"


def test_late_configuration_warns_and_changes_nothing(monkeypatch):
    """This process's backend is running (conftest computed nothing, but other tests have):
    a flag written now would be silently ignored, so it warns instead."""
    jnp.zeros(1).block_until_ready()
    monkeypatch.setenv("XLA_FLAGS", "--xla_foo=1")
    monkeypatch.delenv(ENV_SMALL_LOOPS, raising=False)
    with pytest.warns(RuntimeWarning, match=r"runs several times slower"):
        assert configure_small_loops() is None
    assert os.environ["XLA_FLAGS"] == "--xla_foo=1"


def _hoisting_off():
    flags = os.environ.get("XLA_FLAGS", "")
    return small_loop_threshold() in (None, 0) or f"{SMALL_LOOP_OPTION}=0" in flags


@pytest.mark.slow
@pytest.mark.skipif(_hoisting_off(), reason="the environment turns the hoisting off")
def test_the_plant_sub_step_loop_is_compiled_as_one_function():
    """ident was imported before any computation (conftest), so the option is in effect and
    the plant's sub-step loop is hoisted into one native call: a loop grown past the
    threshold (or the option lost) fails here, not only in the benchmark."""
    from ctrl.rig.plant import plant_integrate
    from ctrl.rig.true_rig import default_plant_config

    assert SMALL_LOOP_OPTION in os.environ.get("XLA_FLAGS", "")
    cfg = default_plant_config()
    z = jnp.zeros(3)
    f = jax.jit(lambda q, qd, tau, n: plant_integrate(cfg, q, qd, z, tau, 1000.0, 1e-3, n))
    hlo = f.lower(z + 0.01, z + 0.5, z + 0.1, jnp.int32(6)).compile().as_text()
    assert hlo.count('xla_cpu_small_call="true"') >= 1
