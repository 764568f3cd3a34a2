"""Programs exported ahead of time (``jax.export``): later processes skip the Python tracing.

JAX's persistent compilation cache (:mod:`ident.core.runtime`) keeps the compiled XLA
programs between processes, but every process still traces each jitted function in Python
and lowers it before the cache can be asked: 1.9 s of tracing and 0.7 s of lowering of the
3.5 s that ``hipsim track`` spent on its programs with a warm cache (2-core machine,
2026-12-23). :func:`exported_jit` is ``jax.jit`` for the few large top-level programs: on
the first call with a new signature (the shapes and dtypes of the array arguments, the
values of the static ones) it traces the function once, serialises it with
``jax.export`` and writes it to ``<compile cache>/export/``; later processes deserialise
that file (milliseconds) instead of tracing. The compiled program then comes out of the
persistent cache as before.

Safety: a file is keyed by a digest of the function's name, its signature (the argument
tree, shapes and dtypes, and the static values, pickled: exact to the bit), the JAX and
jaxlib versions, the float64 setting, the number of local devices (a program with a
``shard_map`` over them is another program for another count) and the source of every
``ident`` and ``ctrl`` module (any code change makes new files). Inside another trace (a
tracer among the arguments), with the compile cache off, or with ``HIPSIM_EXPORT=off``, the
call is the plain ``jax.jit`` of the function; so is a program that ``jax.export`` refuses
(one holding a custom call without a compatibility guarantee, such as LAPACK's ormqr, or a
host callback, such as lineax's checks inside optimistix), and a marker file says so to
later processes.
A file that cannot be read is traced again and rewritten.
The exported program is the same jaxpr as the jitted one; the tests check that the
results are identical bit for bit.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import io
import os
import pickle
import threading
from pathlib import Path

import jax
import numpy as np

__all__ = ["ENV_EXPORT", "ENV_WARM", "compiling_here", "exported_jit", "export_dir",
           "programs_made", "source_digest", "warm_in_background"]

ENV_EXPORT = "HIPSIM_EXPORT"
"""``off`` (also 0, no, false): every :func:`exported_jit` function is a plain ``jax.jit``."""
ENV_WARM = "HIPSIM_WARM"
"""``off`` (also 0, no, false): :func:`warm_in_background` does nothing (the baseline of the
warm-ups in ``benchmarks/bench_pipeline.py``; results are the same either way)."""
_OFF = ("0", "off", "no", "false", "none")
_PACKAGES = ("ident", "ctrl")
_digest_lock = threading.Lock()
_digest: str | None = None


def source_digest() -> str:
    """sha256 of the source of every module of ``ident`` and ``ctrl`` and of the JAX
    versions, settings and device count that shape a program (computed once per process)."""
    global _digest
    with _digest_lock:
        if _digest is None:
            h = hashlib.sha256()
            root = Path(__file__).resolve().parents[2]
            for pkg in _PACKAGES:
                for f in sorted((root / pkg).rglob("*.py")):
                    h.update(str(f.relative_to(root)).encode())
                    h.update(f.read_bytes())
            import jaxlib

            # the device count too: batch_map traces a shard_map over the local devices,
            # so one function is a different program with one CPU device and with two
            h.update(f"jax {jax.__version__} jaxlib {jaxlib.__version__} "
                     f"x64 {jax.config.jax_enable_x64} "
                     f"devices {jax.local_device_count()}".encode())
            _digest = h.hexdigest()
    return _digest


def export_dir() -> Path | None:
    """``<compile cache>/export`` or None when the compile cache or export is off."""
    key = (os.environ.get(ENV_EXPORT), os.environ.get("HIPSIM_COMPILE_CACHE"),
           os.environ.get("XDG_CACHE_HOME"), os.environ.get("HOME"))
    got = _export_dirs.get(key, _UNSET)
    if got is _UNSET:  # once per setting (every call asks: 0.25 ms a time otherwise)
        if (key[0] or "").strip().lower() in _OFF:
            got = None
        else:
            from ident.core.runtime import compile_cache_dir

            d = compile_cache_dir()
            got = None if d is None else d / "export"
        _export_dirs[key] = got
    return got


_UNSET = object()
_export_dirs: dict = {}
_SCALAR = {}  # Python scalar type -> its dtype under jax.jit (x64 decides int and float)


def _spec(leaf):
    """(shape, dtype, weak) of an argument leaf: a Python scalar is weakly typed, as under
    ``jax.jit``, so that the exported program promotes it as the jitted one does."""
    t = type(leaf)
    if t in (bool, int, float, complex):
        dt = _SCALAR.get((t, jax.config.jax_enable_x64))
        if dt is None:
            dt = _SCALAR[(t, jax.config.jax_enable_x64)] = str(jax.numpy.asarray(t(0)).dtype)
        return (), dt, True
    shape, dtype = getattr(leaf, "shape", None), getattr(leaf, "dtype", None)
    if shape is not None and dtype is not None:  # numpy and JAX arrays, without a copy
        return tuple(shape), str(dtype), bool(getattr(leaf, "weak_type", False))
    a = np.asarray(leaf)
    return tuple(a.shape), str(a.dtype), False


def exported_jit(fn=None, *, static_argnames: tuple[str, ...] = ()):
    """``jax.jit(fn, static_argnames=...)``, with the traced program kept on disk.

    Use as a decorator on a module-level pure function of arrays and pytrees of arrays
    (``Params`` included) whose static arguments are hashable and picklable (a lambda, a
    nested function, or a static or pytree node that does not pickle is only jitted). The
    file's key holds the pickled signature, so two statics that differ in any bit are two
    programs. Keyword
    arguments are bound to their positions first, so a call by keyword and one by position
    share a program.
    """
    if fn is None:
        return functools.partial(exported_jit, static_argnames=static_argnames)
    jitted = jax.jit(fn, static_argnames=static_argnames)
    sig = inspect.signature(fn)
    if any(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD, p.POSITIONAL_ONLY)
           for p in sig.parameters.values()):
        return jitted  # called by keyword below: such a signature stays a plain jit
    names = list(sig.parameters)
    static = set(static_argnames)
    memo: dict = {}
    lock = threading.Lock()
    qual = f"{fn.__module__}.{fn.__qualname__}"
    # signature -> Event of a compile that :func:`warm` runs now (set when it ends): a call
    # with that signature waits for it instead of compiling the same program beside it
    inflight: dict = {}
    warmed: set = set()  # signatures warm() compiled

    def signature(args, kwargs):
        """(key, leaves, treedef, passed, stat), or None inside another trace."""
        values = sig.bind(*args, **kwargs).arguments  # defaults left to the function
        passed = tuple(n for n in names if n in values)
        dyn = [values[n] for n in passed if n not in static]
        stat = tuple((n, values[n]) for n in passed if n in static)
        leaves, treedef = jax.tree_util.tree_flatten(dyn)
        if any(isinstance(v, jax.core.Tracer) for v in leaves):
            return None
        specs = tuple(_spec(v) for v in leaves)
        return (passed, treedef, specs, stat), leaves, treedef, passed, stat

    def program(folder, key, treedef, passed, stat):
        """The exported program of ``key`` (loaded or made once), or None: a plain jit."""
        with lock:
            if key in memo:  # made, or None: a plain jit (not asked again)
                return memo[key]
            # the signature by value (pickle: exact floats and arrays, functions by
            # their qualified name); what does not pickle (a lambda, a local function)
            # and a lambda or nested function itself, which is not one name per
            # program, are kept in memory only, as jax.jit does
            try:
                sig_bytes = _signature_bytes(key)
            except Exception:  # noqa: BLE001  (pickle raises several kinds)
                sig_bytes = None
            prog = None if (sig_bytes is None or "<" in qual) else _load_or_export(
                folder, sig_bytes, qual, fn, passed, static, stat, treedef, key[2])
            memo[key] = prog
        return prog

    @functools.wraps(fn)
    def call(*args, **kwargs):
        folder = export_dir()
        if folder is None and not inflight:
            return jitted(*args, **kwargs)
        got = signature(args, kwargs)
        if got is None:
            return jitted(*args, **kwargs)
        key, leaves, treedef, passed, stat = got
        ev = inflight.get(key)
        if ev is not None:
            ev.wait()
        prog = None if folder is None else program(folder, key, treedef, passed, stat)
        if prog is None:
            return jitted(*args, **kwargs)
        run, out_tree, _ = prog
        return jax.tree_util.tree_unflatten(out_tree, run(*leaves))

    def warm(*args, **kwargs) -> bool:
        """Compile the program of these arguments' signature without running it.

        For a worker thread that prepares a program while the caller's thread does other
        work: a later call with the same signature (shapes, dtypes, static values; the
        values of the arrays do not matter) finds the program compiled, and a call that
        comes while the compile runs waits for it. It compiles what the call would: the
        exported program or the plain jit. Returns False where nothing was compiled (inside
        another trace, the signature compiled or being compiled already, an exported program
        read from its file (an earlier process compiled it: the compile cache holds it), or
        a failure: the call then reports it as it would without the warm-up).
        """
        return _warm(args, kwargs, False)

    def prefetch(*args, **kwargs) -> bool:
        """:func:`warm`, and a program read from its file (an earlier process compiled it)
        is looked up now too: lowered, and its executable loaded from the compile cache, in
        this thread, so that the call finds it in memory (a call after ``jit(...).lower(
        ...).compile()`` reuses that executable: 4 ms against 140 ms for a program of 300
        elementwise steps). For a warm process's worker thread while the caller's thread
        does host work. Returns True where it compiled or loaded the program here."""
        return _warm(args, kwargs, True)

    def _warm(args, kwargs, load: bool) -> bool:
        """:func:`warm` (``load`` False) or :func:`prefetch` (True)."""
        got = signature(args, kwargs)
        if got is None:
            return False
        key, leaves, treedef, passed, stat = got
        with lock:
            if key in inflight or key in warmed:
                return False
            ev = inflight[key] = threading.Event()
        try:
            folder = export_dir()
            prog = None if folder is None else program(folder, key, treedef, passed, stat)
            if prog is None:
                jitted.lower(*args, **kwargs).compile()
            elif prog[2] and not load:
                # read from its file: an earlier process compiled it, so the compile cache
                # has it and the call's lookup is all that is left (a warm-up would only
                # move that lookup into this thread, beside the caller's work: prefetch)
                return False
            else:
                prog[0].lower(*leaves).compile()
            warmed.add(key)
            return True
        except Exception:  # noqa: BLE001  (the call itself raises it, with its context)
            return False
        finally:
            ev.set()
            with lock:
                inflight.pop(key, None)

    call.jitted = jitted
    call.warm = warm
    call.prefetch = prefetch
    # programs made so far (the tests' "no recompilation" checks): one per signature kept
    # here, plus those the plain jit made
    call._cache_size = lambda: sum(v is not None for v in memo.values()) + jitted._cache_size()
    return call


_warm_lock = threading.Lock()
_warm_pools: dict = {}
_made = [0]


def programs_made() -> int:
    """Programs this process exported (traced, and so compiled, here) rather than read from
    their files: 0 after a run whose programs all came from the cache of an earlier one,
    where a warm-up has nothing left to do (callers skip optional ones then)."""
    return _made[0]


def compiling_here() -> bool:
    """Whether this process compiles its programs, so that an optional warm-up may pay: one
    was exported here, or programs are not kept (no export folder: nothing tells). False
    while every program so far came from an earlier process's files."""
    return bool(_made[0]) or export_dir() is None


def warm_in_background(fn, *args, lane: str = "warm", **kwargs):
    """Run ``fn(*args, **kwargs)`` (a warm-up: it compiles programs with :func:`exported_jit`'s
    ``warm`` and returns nothing the caller needs) in this process's warm-up thread.

    XLA compiles outside the GIL, so on a machine with a core to spare a program is compiled
    there while the caller traces, compiles or computes something else; the caller's later
    call of the same program waits for that compile instead of repeating it. One worker
    thread per ``lane`` (its name), first come first served within a lane: warm-ups needed
    in that order share a lane, independent ones may take their own. Returns the
    ``concurrent.futures.Future`` (its exceptions are the warm-up's, never the caller's),
    or None with ``HIPSIM_WARM=off``.
    """
    if (os.environ.get(ENV_WARM) or "").strip().lower() in _OFF:
        return None
    with _warm_lock:
        pool = _warm_pools.get(lane)
        if pool is None:
            from concurrent.futures import ThreadPoolExecutor

            pool = _warm_pools[lane] = ThreadPoolExecutor(
                1, thread_name_prefix=f"hipsim-{lane}")
        return pool.submit(fn, *args, **kwargs)


def _signature_bytes(key) -> bytes:
    """The pickle of a signature without the pickler's memo, so that equal values give equal
    bytes whether or not they share objects: with the memo, two ``Params`` holding one
    ``Conventions`` object pickled differently from two holding equal copies, so a later
    ``hipsim pipeline`` missed the comparison's five exported programs and traced them
    again (2.7 s of its 12 s, with the compiled programs then found in the cache)."""
    buf = io.BytesIO()
    p = pickle.Pickler(buf, protocol=4)
    p.fast = True  # no memo (a signature is a tree of values: nothing refers to itself)
    p.dump(key)
    return buf.getvalue()


def _load_or_export(folder: Path, sig_bytes, qual, fn, names, static, stat, treedef, specs):
    h = hashlib.sha256()
    h.update(source_digest().encode())
    h.update(qual.encode())
    h.update(sig_bytes)
    path = folder / f"{qual.rsplit('.', 1)[-1].strip('_')}-{h.hexdigest()[:32]}.bin"
    if path.is_file():
        try:
            blob = pickle.loads(path.read_bytes())
            if blob.get("refused"):
                return None  # an earlier process found it cannot be exported
            exp = jax.export.deserialize(bytearray(blob["exported"]))
            return _runner(exp), blob["out_tree"], True
        except Exception:  # noqa: BLE001  (a damaged or foreign file: trace again)
            pass
    stat_d = dict(stat)
    out_tree = []

    def flat(*lv):
        dyn = jax.tree_util.tree_unflatten(treedef, lv)
        it = iter(dyn)
        kw = {n: (stat_d[n] if n in static else next(it)) for n in names}
        out = fn(**kw)
        o_leaves, o_tree = jax.tree_util.tree_flatten(out)
        out_tree.append(o_tree)
        return o_leaves

    shapes = [jax.ShapeDtypeStruct(s, d, weak_type=w) for s, d, w in specs]
    try:
        exp = jax.export.export(jax.jit(flat))(*shapes)
        blob = bytes(exp.serialize())
    except ImportError:  # jax's serialiser needs flatbuffers (a dependency): without it,
        return None  # a plain jit
    except (ValueError, NotImplementedError, TypeError) as err:
        # a custom call without a compatibility guarantee (LAPACK's ormqr), a host callback
        # (lineax's checks): a plain jit, and later processes do not try again
        _write(folder, path, {"refused": f"{type(err).__name__}: {str(err)[:200]}"})
        return None
    _write(folder, path, {"exported": blob, "out_tree": out_tree[0]})
    with _warm_lock:
        _made[0] += 1
    return _runner(exp), out_tree[0], False


def _runner(exp):
    """The jitted call of an exported program. One traced over several devices (a
    ``shard_map`` inside, as :func:`ctrl.rig.parallel.batch_map` makes) is called with its
    arguments replicated over that many local devices: a plain ``jax.jit(exp.call)`` of
    single-device arrays is refused ("exported for 2 devices and is called in a context
    with 1 devices"); the outputs keep the program's own placement."""
    if exp.nr_devices == 1:
        return jax.jit(exp.call)
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.array(jax.local_devices()[:exp.nr_devices]), ("export",))
    return jax.jit(exp.call, in_shardings=NamedSharding(mesh, PartitionSpec()))


def _write(folder: Path, path: Path, record: dict) -> None:
    try:
        from ident.core.atomic import atomic_write_bytes

        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, pickle.dumps(record), overwrite=True)
    except OSError:  # a read-only cache: run without keeping it
        pass
