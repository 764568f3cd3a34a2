"""Programs exported ahead of time (``ident.core.aot.exported_jit``): the same results as
``jax.jit`` bit for bit, kept on disk so that a later process does not trace, and the plain
``jax.jit`` wherever exporting cannot apply."""

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ident.core import aot


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HIPSIM_COMPILE_CACHE", str(tmp_path / "xla"))
    monkeypatch.delenv("HIPSIM_EXPORT", raising=False)
    return tmp_path / "xla" / "export"


def _poly(params, x, power):
    return {"y": params["a"] * x**power + params["b"], "n": jnp.sum(x)}


def test_same_results_as_jit_and_a_file_per_signature(cache):
    f = aot.exported_jit(_poly, static_argnames=("power",))
    p = {"a": jnp.asarray(1.5), "b": jnp.arange(3.0)}
    x = np.linspace(0.0, 1.0, 3)
    for power in (2, 3):
        got, want = f(p, x, power=power), f.jitted(p, x, power=power)
        assert np.array_equal(got["y"], want["y"]) and np.array_equal(got["n"], want["n"])
    assert np.array_equal(f(p, x, 2)["y"], f(p, x, power=2)["y"])  # by position: one program
    assert len(list(cache.iterdir())) == 2
    f(p, np.linspace(0.0, 1.0, 3)[:, None] * np.ones((1, 3)), 2)  # another shape: another
    # program
    assert len(list(cache.iterdir())) == 3


def test_inside_another_trace_and_switched_off_it_is_plain_jit(cache, monkeypatch):
    f = aot.exported_jit(_poly, static_argnames=("power",))
    p = {"a": jnp.asarray(2.0), "b": jnp.zeros(3)}
    xs = np.arange(6.0).reshape(2, 3)
    batched = jax.vmap(lambda x: f(p, x, 2)["y"])(xs)  # tracers: nothing exported
    assert np.array_equal(batched, 2.0 * xs**2) and not cache.exists()
    monkeypatch.setenv("HIPSIM_EXPORT", "off")
    assert np.array_equal(f(p, xs[0], 2)["y"], 2.0 * xs[0] ** 2) and not cache.exists()


def test_a_later_process_loads_the_program_without_tracing_and_a_damaged_file_is_redone(
        tmp_path, cache):
    mod = tmp_path / "toymod.py"
    mod.write_text(textwrap.dedent('''
        import sys
        from pathlib import Path
        import jax.numpy as jnp
        import ident
        from ident.core.aot import exported_jit

        @exported_jit
        def twice(x):
            n = Path(sys.argv[1])
            n.write_text(str(int(n.read_text() or 0) + 1))  # runs only when traced
            return 2.0 * jnp.sin(x)

        if __name__ == "__main__":
            print(repr(float(twice(jnp.asarray(0.3))[()])))
    '''))
    count = tmp_path / "traces.txt"
    count.write_text("")

    def run():
        return subprocess.run([sys.executable, str(mod), str(count)], check=True,
                              capture_output=True, text=True).stdout.strip()

    first = run()
    assert count.read_text() == "1"
    assert run() == first and count.read_text() == "1"  # loaded: not traced again
    (f,) = cache.iterdir()
    f.write_bytes(b"not a program")
    assert run() == first and count.read_text() == "2"  # traced again, file rewritten
    assert run() == first and count.read_text() == "2"


def test_the_forward_kinematics_program_is_the_jitted_one(cache):
    import ident
    from ident.model import fk_solver

    p = ident.default_params()
    q = np.array([[0.2, -0.05, 0.1], [0.0, 0.1, -0.2]])
    L1 = ident.kinematics(p, q, np.zeros_like(q), np.zeros_like(q)).L[:, 0, :]
    got = ident.forward_kinematics(p, L1)
    args = (p, jnp.asarray(L1), jnp.zeros(3), jnp.asarray(1e-12), jnp.asarray(30, jnp.int32),
            jnp.asarray(0.2), jnp.asarray(1.5))
    want = fk_solver._fk_batched.jitted(*args)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert np.abs(np.asarray(got.q) - q).max() < 1e-12
    assert len(list(cache.iterdir())) == 1


def _add(x, k):
    return x + k


def _shift(x, k, how):
    return how(x + k)


def test_python_scalars_promote_as_under_jit_and_unnamed_programs_stay_in_memory(cache):
    f = aot.exported_jit(_add)
    x = jnp.arange(3, dtype=jnp.int32)
    assert f(x, 2).dtype == jax.jit(_add)(x, 2).dtype == jnp.int32
    assert np.array_equal(f(x, 2), x + 2) and len(list(cache.iterdir())) == 1
    g = aot.exported_jit(_shift, static_argnames=("how",))
    assert np.array_equal(g(x, 1, how=lambda v: -v), -(x + 1))  # a lambda as a static:
    assert len(list(cache.iterdir())) == 1  # its repr holds an address, not kept on disk
    for h in (aot.exported_jit(lambda v: v + 1), aot.exported_jit(lambda v: v - 1)):
        h(x)  # two lambdas of one signature: one name, so neither is kept
    assert len(list(cache.iterdir())) == 1


def _qr_solve(a, b):
    import lineax as lx  # its QR solve carries a host callback (its checks): not exportable

    return lx.linear_solve(lx.MatrixLinearOperator(a), b, solver=lx.QR()).value


def test_a_program_jax_export_refuses_stays_a_plain_jit_and_is_not_tried_again(cache):
    f = aot.exported_jit(_qr_solve)
    a = np.random.default_rng(0).normal(size=(6, 3))
    b = a @ np.array([1.0, -2.0, 0.5])
    assert np.allclose(f(a, b), [1.0, -2.0, 0.5])
    (marker,) = cache.iterdir()
    import pickle

    assert "refused" in pickle.loads(marker.read_bytes())
    g = aot.exported_jit(_qr_solve)  # another process's view: the marker is read, no export
    assert np.array_equal(g(a, b), f.jitted(a, b))


class _Compiles:
    """Counts XLA backend compiles (JAX's monitoring events) while it is entered."""

    def __init__(self):
        self.n = 0
        self.on = False
        jax.monitoring.register_event_duration_secs_listener(self._listen)

    def _listen(self, event, duration, **kwargs):
        if self.on and event == "/jax/core/compile/backend_compile_duration":
            self.n += 1

    def __enter__(self):
        self.n, self.on = 0, True
        return self

    def __exit__(self, *exc):
        self.on = False


def _rollout(x, a, steps):
    """A scan whose compile takes a noticeable time (unrolled), for the warm-up tests."""
    def body(c, _):
        c = jnp.tanh(c @ c.T * 1e-3 + a) + jnp.sin(c)
        return c, jnp.sum(c)

    return jax.lax.scan(body, x, None, length=steps, unroll=40)[1]


@pytest.mark.parametrize("export,steps", [("on", 80), ("off", 90)])
def test_warm_compiles_without_running_and_the_call_compiles_nothing(cache, monkeypatch,
                                                                     export, steps):
    # (a step count of its own per case: JAX keeps compiled programs per process)
    monkeypatch.setenv("HIPSIM_EXPORT", export)
    f = aot.exported_jit(_rollout, static_argnames=("steps",))
    x = jnp.asarray(np.full((8, 8), 0.1))
    counter = _Compiles()
    with counter:
        assert f.warm(jnp.zeros((8, 8)), 0.5, steps=steps)  # other values, one signature
    assert counter.n >= 1
    assert not f.warm(x, 0.25, steps=steps)  # compiled already: nothing to do
    with counter:
        got = f(x, 0.25, steps=steps)
    assert counter.n == 0
    assert np.array_equal(got, jax.jit(_rollout, static_argnames=("steps",))(x, 0.25,
                                                                             steps=steps))
    # a weakly typed array (jnp.full of a Python float) is another signature, as under jit
    assert f.warm(jnp.full((8, 8), 0.1), 0.25, steps=steps)
    with counter:
        f(x, 0.25, steps=steps + 1)  # another static value: another program, compiled by
    assert counter.n >= 1  # the call


def test_a_call_during_the_warm_up_waits_for_its_compile(cache):
    import threading
    import time

    f = aot.exported_jit(_rollout, static_argnames=("steps",))
    x = jnp.asarray(np.full((8, 8), 0.1))
    counter = _Compiles()
    with counter:
        t = threading.Thread(target=f.warm, args=(x, 0.5), kwargs={"steps": 400})
        t.start()
        time.sleep(0.05)  # the compile of 400 steps unrolled by 40 takes far longer
        got = f(x, 0.5, steps=400)
        t.join()
    assert counter.n == 1  # one compile, in the warm-up thread; the call waited for it
    assert np.array_equal(got, f.jitted(x, 0.5, steps=400))


def test_warm_is_a_no_op_inside_a_trace_or_on_bad_input_and_can_be_switched_off(
        cache, monkeypatch):
    f = aot.exported_jit(_poly, static_argnames=("power",))
    p = {"a": jnp.asarray(2.0), "b": jnp.zeros(3)}
    assert not jax.jit(lambda x: jnp.asarray(f.warm(p, x, 2)))(np.zeros(3)).shape
    with pytest.raises(TypeError):  # the call raises what the warm-up kept quiet about
        assert not f.warm(p, "not an array", 2)
        f(p, "not an array", 2)
    ran = []
    monkeypatch.setenv("HIPSIM_WARM", "off")
    assert aot.warm_in_background(ran.append, 1) is None and ran == []
    monkeypatch.setenv("HIPSIM_WARM", "on")
    aot.warm_in_background(ran.append, 1).result()
    assert ran == [1]


def test_warm_up_lanes_are_threads_of_their_own(monkeypatch):
    import threading

    monkeypatch.delenv("HIPSIM_WARM", raising=False)
    gate = threading.Event()
    blocked = aot.warm_in_background(gate.wait, 10.0, lane="test-a")
    queued = aot.warm_in_background(lambda: "after", lane="test-a")  # first come, first served
    other = aot.warm_in_background(threading.current_thread, lane="test-b")
    assert other.result(timeout=10.0).name.startswith("hipsim-test-b")  # not held by lane a
    assert not queued.done()
    gate.set()
    assert blocked.result(timeout=10.0) and queued.result(timeout=10.0) == "after"


def test_a_warm_up_of_a_program_an_earlier_process_compiled_does_nothing(tmp_path, cache):
    mod = tmp_path / "warmmod.py"
    mod.write_text(textwrap.dedent('''
        import jax.numpy as jnp
        import ident
        from ident.core.aot import exported_jit, programs_made

        @exported_jit
        def thrice(x):
            return 3.0 * jnp.cos(x)

        if __name__ == "__main__":
            print(thrice.warm(jnp.asarray(0.3)), repr(float(thrice(jnp.asarray(0.3))[()])),
                  programs_made())
    '''))

    def run():
        return subprocess.run([sys.executable, str(mod)], check=True, capture_output=True,
                              text=True).stdout.split()

    first, second = run(), run()
    assert first[0] == "True" and second[0] == "False"  # compiled, then only looked up
    assert first[2] == "1" and second[2] == "0"  # exported by the first process only
    assert first[1] == second[1]  # the same program's result (XLA's cosine, within ulps
    assert abs(float(first[1]) - 3.0 * np.cos(0.3)) < 1e-15  # of libm's)


def test_a_prefetch_loads_what_an_earlier_process_compiled_and_the_call_finds_it(tmp_path,
                                                                                 cache):
    """``prefetch`` of a program read from its file looks its executable up in the compile
    cache in the prefetching thread: the call after it neither lowers nor looks up again."""
    mod = tmp_path / "prefetchmod.py"
    mod.write_text(textwrap.dedent('''
        import threading
        import jax.numpy as jnp
        import numpy as np
        from jax._src import compiler
        import ident
        from ident.core.aot import exported_jit

        @exported_jit
        def thrice(x):
            return 3.0 * jnp.cos(x) + jnp.sin(2.0 * x)

        lookups = []
        real = compiler.compile_or_get_cached
        def counted(*a, **k):
            lookups.append(threading.current_thread().name)
            return real(*a, **k)
        compiler.compile_or_get_cached = counted

        if __name__ == "__main__":
            x = np.asarray(0.3)  # (jnp.asarray would compile a program of its own)
            t = threading.Thread(target=lambda: print(thrice.prefetch(x)), name="prefetcher")
            t.start()
            t.join()
            print(repr(float(thrice(x))), sorted(set(lookups)), len(lookups))
    '''))

    def run():
        return subprocess.run([sys.executable, str(mod)], check=True, capture_output=True,
                              text=True).stdout.split("\n")

    first, second = run(), run()
    assert first[0] == "True" and second[0] == "True"  # compiled, then loaded
    # in the second process every lookup ran in the prefetching thread, none in the call
    assert second[1].split(" ", 1)[1] == "['prefetcher'] 1", second
    assert first[1].split()[0] == second[1].split()[0]  # the same program, the same result


def _norm_gap(a, b):
    return jnp.sum((a.lever_length - b.lever_length) ** 2)


def test_equal_statics_name_one_file_whether_or_not_they_share_objects(cache):
    """Two Params that hold one Conventions object and two that hold equal copies are the
    same signature: a later process (here a second wrapper, with a memo of its own) reads
    the first one's file instead of exporting again (the pickle's memo once made them two
    files, and a warm hipsim pipeline traced the comparison's programs again)."""
    import dataclasses

    from ident.model.params import default_params

    p = default_params()
    twin = dataclasses.replace(p, conv=dataclasses.replace(p.conv))
    assert twin.conv == p.conv and twin.conv is not p.conv
    first = aot.exported_jit(_norm_gap)
    made = aot.programs_made()
    assert float(first(p, p)) == 0.0  # the two arguments share one Conventions object
    assert aot.programs_made() == made + 1 and len(list(cache.iterdir())) == 1
    later = aot.exported_jit(_norm_gap)  # as in a new process: nothing in memory
    assert float(later(p, twin)) == 0.0  # equal copies: the same file, read, not exported
    assert aot.programs_made() == made + 1 and len(list(cache.iterdir())) == 1


_SPLIT_PROGRAM = '''
import sys
import numpy as np
import jax.numpy as jnp
import ident
from ident.core.aot import exported_jit
from ctrl.rig.parallel import batch_map

@exported_jit
def lanes(x, w):
    return batch_map(lambda xi: jnp.tanh(w * xi) + xi ** 2, x)

x = np.linspace(-1.0, 1.0, 6)
got = np.asarray(lanes(x, 0.7))
want = np.tanh(0.7 * x) + x ** 2
assert np.allclose(got, want, rtol=1e-14, atol=0.0), (got, want)
print(got.tobytes().hex())
'''


def test_a_program_split_over_several_devices_is_exported_and_called_again(tmp_path, cache):
    """``batch_map`` inside an exported program makes one for two devices: a later process
    calls it (a plain ``jax.jit(exp.call)`` of single-device arrays was refused: 'exported
    for 2 devices and is called in a context with 1 devices'), and a process with one
    device, on the same cache, makes its own file (the device count is in the key)."""
    import os

    def run(devices):
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
        r = subprocess.run([sys.executable, "-c", _SPLIT_PROGRAM], capture_output=True,
                           text=True, env=env, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        return r.stdout.strip()

    first = run(2)
    assert len(list(cache.iterdir())) == 1
    assert run(2) == first  # read from its file and called
    assert len(list(cache.iterdir())) == 1
    one = run(1)
    assert len(list(cache.iterdir())) == 2
    assert np.allclose(np.frombuffer(bytes.fromhex(one)), np.frombuffer(bytes.fromhex(first)),
                       rtol=1e-14, atol=0.0)
