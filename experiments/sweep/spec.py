"""The sweep specification: a TOML file read into a checked, hashed :class:`SweepSpec`.

Every key is documented in ``docs/sweep.md``; an unknown key anywhere is an error naming the
table and the known keys. :func:`load_spec` checks everything a task would otherwise find out
late (axis names and values, stage order, option ranges, empty grids), so a bad spec fails
before any task starts. :func:`expand` turns the grids into points and :func:`batches` the
points into tasks.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["SCHEMA", "AXES", "AXIS_DEFAULTS", "STAGES", "OUTPUTS", "SpecError", "SweepSpec",
           "Point", "Task", "builtin_spec_path", "load_spec", "to_toml", "parse_spec", "expand",
           "batches", "spec_hash"]

SCHEMA = "hipsim.sweep/1"
STAGES = ("generate", "identify", "compare")
"""The stages in order; a spec runs a prefix of them."""

AXES = ("profile", "friction_law", "cycles", "torque_noise", "torque_gain_error", "model",
        "method", "controller", "seed")
"""The axes, in expansion order (seed last: the seeds of one configuration are adjacent)."""

AXIS_DEFAULTS = {"profile": "iso14242-walking", "friction_law": "stribeck", "cycles": 4,
                 "torque_noise": 5e-3, "torque_gain_error": 0.01, "model": "default",
                 "method": "wls", "controller": "augmented-friction", "seed": 0}
"""The value of an axis a grid does not name (the simulated rig's defaults)."""

OUTPUTS = ("estimates", "errors", "coverage", "gains", "validation", "tracking", "timings")
"""Column groups of the result table that ``[outputs] keep`` may list (all by default)."""

_TOP = {"schema", "name", "description", "stages", "grid", "generate", "identify", "compare",
        "run", "outputs"}
_GENERATE = {"source": "rig", "warmup_cycles": 1, "ideal_sensors": False,
             "rate_hz": 1000.0}
_IDENTIFY = {"cutoff_hz": "auto", "holdout_cycles": 2, "min_screw_speed": 10.0,
             "torque_gains": True, "torque_calibration_std": 0.01,
             "noise_only_intervals": False, "derivatives": "butter"}
_COMPARE = {"cycles": 2, "reference": "plain-pd", "warmup_s": 0.2}
_RUN = {"batch": 1, "retries": 1}
_OPTIONAL = {"generate": {"vmap": False}, "compare": {"draws": 0}}
"""Keys added after the first specs were written: at their default they are left out of the
normalised spec, so the hash of a spec that does not name them is what it was."""
_MAX_DRAWS = 10_000
_OUTPUTS = {"keep": list(OUTPUTS)}
_VALUE_FORMS = {"range", "linspace", "logspace", "draw"}
_DRAW = {"draw", "low", "high", "n", "seed"}


class SpecError(ValueError):
    """A sweep spec that cannot run: names the file, the table/key and what was expected."""


@dataclass(frozen=True)
class Point:
    """One point of the sweep.

    Attributes:
        index: position in the expansion (0-based); key: 16 hex digits of the hash of the
            axis values (stable across runs of the same spec).
        axes: axis -> value, every axis of :data:`AXES`.
    """

    index: int
    key: str
    axes: dict


@dataclass(frozen=True)
class Task:
    """A batch of points that differ only in their seed; one call of the task function."""

    index: int
    points: tuple[Point, ...]


@dataclass(frozen=True)
class SweepSpec:
    """A checked sweep spec (plain values, JSON-able).

    Attributes:
        name, description: free text. stages: a prefix of :data:`STAGES`.
        grids: list of {axis: [values]} (each a product; the points are their union).
        generate, identify, compare, run, outputs: the option tables, defaults filled.
        source: where the spec came from (path or "<string>"); text: the TOML as given.
        hash: "sha256:..." of everything but the description and source.
    """

    name: str
    description: str
    stages: tuple[str, ...]
    grids: tuple
    generate: dict
    identify: dict
    compare: dict
    run: dict
    outputs: dict
    source: str
    hash: str
    text: str = ""

    def to_dict(self) -> dict:
        """The normalised spec (what is hashed, plus the description)."""
        return {"schema": SCHEMA, "name": self.name, "description": self.description,
                "stages": list(self.stages), "grids": [dict(g) for g in self.grids],
                "generate": self.generate, "identify": self.identify,
                "compare": self.compare, "run": self.run, "outputs": self.outputs}

    def settings(self) -> dict:
        """What a task needs besides its points (plain JSON)."""
        d = self.to_dict()
        return {k: d[k] for k in ("stages", "generate", "identify", "compare", "outputs")} | {
            "spec_hash": self.hash, "retries": self.run["retries"]}


SPECS_DIR = Path(__file__).resolve().parent / "specs"


def builtin_spec_path(name: str) -> Path:
    """The shipped spec ``experiments/sweep/specs/NAME.toml``.

    Raises:
        FileNotFoundError: no such spec (the message lists them).
    """
    path = SPECS_DIR / f"{name}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in SPECS_DIR.glob("*.toml"))
        raise FileNotFoundError(f"builtin:{name}: no such spec; the built-in specs are "
                                f"{', '.join(known)}")
    return path


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        if isinstance(v, float) and not math.isfinite(v):
            raise SpecError(f"to_toml: {v!r} has no TOML form here")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise SpecError(f"to_toml: cannot write {type(v).__name__} {v!r}")


def to_toml(d: dict) -> str:
    """TOML text of a spec given as plain data (the layout of a spec file).

    ``d`` holds top-level scalars/lists, tables (``generate``, ``run``, ...) and ``grid``
    as a table or a list of tables; :func:`parse_spec` of the text gives it back.
    """
    lines = []
    for k, v in d.items():
        if k != "grid" and not isinstance(v, dict):
            lines.append(f"{k} = {_toml_value(v)}")
    grids = d.get("grid", [])
    grids = [grids] if isinstance(grids, dict) else grids
    for g in grids:
        lines += ["", "[grid]" if len(grids) == 1 else "[[grid]]"]
        lines += [f"{a} = {_toml_value(x)}" for a, x in g.items()]
    for k, v in d.items():
        if k != "grid" and isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{a} = {_toml_value(x)}" for a, x in v.items()]
    return "\n".join(lines) + "\n"


def spec_hash(d: dict) -> str:
    """sha256 of the canonical JSON of a normalised spec without its description."""
    core = {k: v for k, v in d.items() if k != "description"}
    text = json.dumps(core, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def load_spec(path) -> SweepSpec:
    """Read and check a spec file.

    Raises:
        FileNotFoundError: no such file. SpecError: bad TOML or a bad key/value (named).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such sweep spec")
    return parse_spec(path.read_text(encoding="utf-8"), str(path))


def parse_spec(text: str, source: str = "<string>") -> SweepSpec:
    """Check a spec given as TOML text (``source`` names it in errors)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"{source}: not valid TOML: {err}") from None
    _known(raw, _TOP, source, "the top level")
    if raw.get("schema", SCHEMA) != SCHEMA:
        raise SpecError(f"{source}: schema: expected {SCHEMA!r}, got {raw['schema']!r}")
    name = _str(raw.get("name", Path(source).stem), source, "name")
    description = _str(raw.get("description", ""), source, "description")
    stages = _stages(raw.get("stages", list(STAGES)), source)
    tables = {}
    for tname, defaults in (("generate", _GENERATE), ("identify", _IDENTIFY),
                            ("compare", _COMPARE), ("run", _RUN), ("outputs", _OUTPUTS)):
        t = raw.get(tname, {})
        if not isinstance(t, dict):
            raise SpecError(f"{source}: [{tname}]: expected a table")
        _known(t, set(defaults) | set(_OPTIONAL.get(tname, {})), source, f"[{tname}]")
        tables[tname] = {**defaults, **t}
    _check_options(tables, stages, source)
    for tname, opt in _OPTIONAL.items():
        for k, default in opt.items():
            v = tables[tname].get(k, default)
            if v == default and type(v) is type(default):
                tables[tname].pop(k, None)
    grids = raw.get("grid")
    if grids is None:
        raise SpecError(f"{source}: no [grid] table: name at least one axis of {AXES}")
    grids = [grids] if isinstance(grids, dict) else grids
    if not isinstance(grids, list) or not grids:
        raise SpecError(f"{source}: grid: expected a [grid] table or [[grid]] tables")
    norm = []
    for k, g in enumerate(grids):
        where = "[grid]" if len(grids) == 1 else f"[[grid]] #{k + 1}"
        if not isinstance(g, dict) or not g:
            raise SpecError(f"{source}: {where}: empty grid: name at least one axis of {AXES}")
        unknown = sorted(set(g) - set(AXES))
        if unknown:
            raise SpecError(f"{source}: {where}: unknown axis {', '.join(map(repr, unknown))}; "
                            f"the axes are {', '.join(AXES)}")
        norm.append({a: _axis_values(a, g[a], source, f"{where} {a}") for a in AXES if a in g})
    _check_axes_against_stages(norm, stages, tables, source)
    d = {"schema": SCHEMA, "name": name, "description": description, "stages": list(stages),
         "grids": norm, **tables}
    return SweepSpec(name=name, description=description, stages=stages, grids=tuple(norm),
                     source=source, hash=spec_hash(d), text=text, **tables)


def expand(spec: SweepSpec) -> list[Point]:
    """The points of every grid, in order (duplicates across grids are an error)."""
    points, seen = [], {}
    for g in spec.grids:
        names = [a for a in AXES if a in g]
        for combo in itertools.product(*(g[a] for a in names)):
            axes = {**AXIS_DEFAULTS, **dict(zip(names, combo, strict=True))}
            if spec.generate["source"] == "exact":
                axes["friction_law"] = "none"  # no plant: the axis does not apply
            key = _point_key(axes)
            if key in seen:
                raise SpecError(f"{spec.source}: point {axes} appears twice (grids overlap)")
            seen[key] = len(points)
            points.append(Point(index=len(points), key=key, axes=axes))
    return points


def batches(spec: SweepSpec, points: list[Point]) -> list[Task]:
    """Group consecutive points that differ only in the seed, ``[run] batch`` at most each."""
    size = spec.run["batch"]
    tasks, cur = [], []

    def conf(p):
        return tuple((a, v) for a, v in p.axes.items() if a != "seed")

    for p in points:
        if cur and (len(cur) == size or conf(cur[0]) != conf(p)):
            tasks.append(Task(index=len(tasks), points=tuple(cur)))
            cur = []
        cur.append(p)
    if cur:
        tasks.append(Task(index=len(tasks), points=tuple(cur)))
    return tasks


def _point_key(axes: dict) -> str:
    text = json.dumps(axes, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _known(t: dict, known: set, source: str, where: str) -> None:
    unknown = sorted(set(t) - known)
    if unknown:
        raise SpecError(f"{source}: {where}: unknown key {', '.join(map(repr, unknown))}; "
                        f"expected one of {', '.join(sorted(known))}")


def _str(v, source, where) -> str:
    if not isinstance(v, str):
        raise SpecError(f"{source}: {where}: expected a string, got {v!r}")
    return v


def _stages(v, source) -> tuple[str, ...]:
    if not isinstance(v, list) or not v:
        raise SpecError(f"{source}: stages: expected a non-empty list, a prefix of {STAGES}")
    bad = [s for s in v if s not in STAGES]
    if bad:
        raise SpecError(f"{source}: stages: unknown stage {', '.join(map(repr, bad))}; the "
                        f"stages are {', '.join(STAGES)} (a prefix of them)")
    if tuple(v) != STAGES[: len(v)]:
        raise SpecError(f"{source}: stages: {v} is not a prefix of {list(STAGES)} (each stage "
                        "needs the one before)")
    return tuple(v)


def _num(v, lo, source, where, integer=False, hi=math.inf):
    ok = not isinstance(v, bool) and isinstance(v, int if integer else int | float)
    if not ok or not (lo <= v <= hi) or (not integer and not math.isfinite(v)):
        kind = "an integer" if integer else "a finite number"
        rng = f">= {lo}" + ("" if hi == math.inf else f" and <= {hi}")
        raise SpecError(f"{source}: {where}: expected {kind} {rng}, got {v!r}")
    return int(v) if integer else float(v)


def _choices():
    from ctrl.compare.variants import VARIANTS
    from ctrl.rig.plant import FRICTION_LAWS
    from ident.fit.solvers import METHODS
    from ident.model.profiles import BUILTIN_PROFILES
    from ident.model.regressor import MODELS

    return {"profile": tuple(BUILTIN_PROFILES), "friction_law": tuple(FRICTION_LAWS),
            "model": tuple(MODELS), "method": tuple(METHODS), "controller": tuple(VARIANTS)}


def _axis_value(axis: str, v, source, where):
    if axis in ("seed", "cycles"):
        return _num(v, 0 if axis == "seed" else 1, source, where, integer=True)
    if axis in ("torque_noise", "torque_gain_error"):
        return _num(v, 0.0, source, where)
    choices = _choices()[axis]
    if v not in choices:
        raise SpecError(f"{source}: {where}: expected one of {', '.join(choices)}, got {v!r}")
    return v


def _axis_values(axis: str, v, source, where) -> list:
    """An axis's values: a list, or {range|linspace|logspace = [...]}, or a random draw."""
    if isinstance(v, dict):
        forms = set(v) & _VALUE_FORMS
        if len(forms) != 1:
            raise SpecError(f"{source}: {where}: expected a list, or a table with one of "
                            f"{', '.join(sorted(_VALUE_FORMS))}, got {v!r}")
        form = forms.pop()
        if form == "draw":
            vals = _draw(axis, v, source, where)
        else:
            _known(v, {form}, source, where)
            args = v[form]
            if not isinstance(args, list):
                raise SpecError(f"{source}: {where}: {form}: expected a list")
            vals = _form(axis, form, args, source, where)
    elif isinstance(v, list):
        vals = v
    else:
        vals = [v]
    if not vals:
        raise SpecError(f"{source}: {where}: empty grid (no values)")
    out = [_axis_value(axis, x, source, f"{where}[{i}]") for i, x in enumerate(vals)]
    if len(set(out)) != len(out):
        raise SpecError(f"{source}: {where}: repeated values {out}")
    return out


def _form(axis, form, args, source, where) -> list:
    if form == "range":
        if axis not in ("seed", "cycles") or not 1 <= len(args) <= 3:
            raise SpecError(f"{source}: {where}: range = [stop] | [start, stop] | [start, "
                            "stop, step] of integers, for seed or cycles only")
        ints = [_num(a, -(2**62), source, f"{where} range", integer=True) for a in args]
        return list(range(*ints))
    if axis not in ("torque_noise", "torque_gain_error") or len(args) != 3:
        raise SpecError(f"{source}: {where}: {form} = [start, stop, n], for torque_noise or "
                        "torque_gain_error only")
    a, b = (_num(x, 0.0, source, f"{where} {form}") for x in args[:2])
    n = _num(args[2], 1, source, f"{where} {form} n", integer=True)
    if form == "logspace":
        if a <= 0 or b <= 0:
            raise SpecError(f"{source}: {where}: logspace: start and stop must be > 0")
        return [float(x) for x in np.geomspace(a, b, n)]
    return [float(x) for x in np.linspace(a, b, n)]


def _draw(axis, v, source, where) -> list:
    """{draw = "uniform"|"loguniform"|"integers", low, high, n, seed = 0}: n random values."""
    _known(v, _DRAW, source, where)
    kind = v["draw"]
    for k in ("low", "high", "n"):
        if k not in v:
            raise SpecError(f"{source}: {where}: draw needs low, high and n")
    n = _num(v["n"], 1, source, f"{where} n", integer=True)
    rng = np.random.default_rng(_num(v.get("seed", 0), 0, source, f"{where} seed",
                                     integer=True))
    if kind == "integers":
        if axis not in ("seed", "cycles"):
            raise SpecError(f"{source}: {where}: draw = 'integers' is for seed or cycles")
        lo, hi = (_num(v[k], 0, source, f"{where} {k}", integer=True) for k in ("low", "high"))
        if hi - lo < n:
            raise SpecError(f"{source}: {where}: cannot draw {n} distinct integers in "
                            f"[{lo}, {hi})")
        return [int(x) for x in np.sort(rng.choice(np.arange(lo, hi), n, replace=False))]
    if axis not in ("torque_noise", "torque_gain_error"):
        raise SpecError(f"{source}: {where}: draw = {kind!r} is for torque_noise or "
                        "torque_gain_error; use draw = 'integers' for seed or cycles")
    lo, hi = (_num(v[k], 0.0, source, f"{where} {k}") for k in ("low", "high"))
    if not lo < hi:
        raise SpecError(f"{source}: {where}: expected low < high")
    if kind == "uniform":
        return [float(x) for x in rng.uniform(lo, hi, n)]
    if kind == "loguniform":
        if lo <= 0:
            raise SpecError(f"{source}: {where}: loguniform needs low > 0")
        return [float(x) for x in np.exp(rng.uniform(np.log(lo), np.log(hi), n))]
    raise SpecError(f"{source}: {where}: draw: expected 'uniform', 'loguniform' or "
                    f"'integers', got {kind!r}")


def _check_options(t: dict, stages, source) -> None:
    g, i, c, r, o = (t[k] for k in ("generate", "identify", "compare", "run", "outputs"))
    if g["source"] not in ("rig", "exact"):
        raise SpecError(f"{source}: [generate] source: expected 'rig' (the simulated rig's "
                        f"closed loop) or 'exact' (analytic motion), got {g['source']!r}")
    g["warmup_cycles"] = _num(g["warmup_cycles"], 0, source, "[generate] warmup_cycles",
                              integer=True)
    g["rate_hz"] = _num(g["rate_hz"], 1.0, source, "[generate] rate_hz")
    if not isinstance(g["ideal_sensors"], bool):
        raise SpecError(f"{source}: [generate] ideal_sensors: expected true or false")
    if i["cutoff_hz"] != "auto":
        i["cutoff_hz"] = _num(i["cutoff_hz"], 1e-6, source, "[identify] cutoff_hz")
    i["holdout_cycles"] = _num(i["holdout_cycles"], 0, source, "[identify] holdout_cycles",
                               integer=True)
    i["min_screw_speed"] = _num(i["min_screw_speed"], 0.0, source,
                                "[identify] min_screw_speed")
    i["torque_calibration_std"] = _num(i["torque_calibration_std"], 0.0, source,
                                       "[identify] torque_calibration_std")
    for k in ("torque_gains", "noise_only_intervals"):
        if not isinstance(i[k], bool):
            raise SpecError(f"{source}: [identify] {k}: expected true or false")
    if i["derivatives"] not in ("butter", "kalman"):
        raise SpecError(f"{source}: [identify] derivatives: expected 'butter' or 'kalman'")
    c["cycles"] = _num(c["cycles"], 1, source, "[compare] cycles", integer=True)
    c["warmup_s"] = _num(c["warmup_s"], 0.0, source, "[compare] warmup_s")
    if c["reference"] not in _choices()["controller"]:
        raise SpecError(f"{source}: [compare] reference: expected one of "
                        f"{', '.join(_choices()['controller'])}, got {c['reference']!r}")
    r["batch"] = _num(r["batch"], 1, source, "[run] batch", integer=True)
    r["retries"] = _num(r["retries"], 0, source, "[run] retries", integer=True, hi=5)
    if "vmap" in g:
        if not isinstance(g["vmap"], bool):
            raise SpecError(f"{source}: [generate] vmap: expected true or false, got "
                            f"{g['vmap']!r}")
        if g["vmap"] and g["source"] != "rig":
            raise SpecError(f"{source}: [generate] vmap = true simulates the seeds of a task "
                            "in one closed-loop run: only with source = 'rig' (exact "
                            "motion's least squares batches the seeds by itself)")
        if g["vmap"] and r["batch"] < 2:
            raise SpecError(f"{source}: [generate] vmap = true needs [run] batch >= 2 (the "
                            f"seeds simulated together), got batch = {r['batch']}")
    if "draws" in c:
        c["draws"] = _num(c["draws"], 0, source, "[compare] draws", integer=True,
                          hi=_MAX_DRAWS)
        if c["draws"] and "compare" not in stages:
            raise SpecError(f"{source}: [compare] draws = {c['draws']} needs the 'compare' "
                            f"stage, which stages = {list(stages)} does not run")
    keep = o["keep"]
    if not isinstance(keep, list) or any(k not in OUTPUTS for k in keep):
        raise SpecError(f"{source}: [outputs] keep: expected a list of {', '.join(OUTPUTS)}, "
                        f"got {keep!r}")


def _check_axes_against_stages(grids, stages, t, source) -> None:
    """Axes that a spec's stages would silently ignore are errors."""
    named = set().union(*grids)
    exact = t["generate"]["source"] == "exact"
    needs = {"method": "identify", "model": "identify", "controller": "compare"}
    for axis, stage in needs.items():
        if axis in named and stage not in stages:
            raise SpecError(f"{source}: axis {axis!r} needs the {stage!r} stage, which "
                            f"stages = {list(stages)} does not run")
    if exact:
        if "compare" in stages:
            raise SpecError(f"{source}: [generate] source = 'exact' has no simulated rig to "
                            "compare controllers on: stages must be a prefix of "
                            "['generate', 'identify']")
        if "friction_law" in named:
            raise SpecError(f"{source}: axis 'friction_law' has no effect with [generate] "
                            "source = 'exact' (no simulated plant)")
        models = {m for g in grids for m in g.get("model", [AXIS_DEFAULTS["model"]])}
        if models != {"default"}:
            raise SpecError(f"{source}: [generate] source = 'exact' fits the 'default' model "
                            f"only (its truth is defined in that structure), got {sorted(models)}")
    if "compare" in stages:
        for g in grids:
            for law in g.get("friction_law", [AXIS_DEFAULTS["friction_law"]]):
                for ctl in g.get("controller", [AXIS_DEFAULTS["controller"]]):
                    if ctl == "augmented-lugre":
                        raise SpecError(f"{source}: controller 'augmented-lugre' needs the "
                                        "identified LuGre dynamics, which a sweep does not fit")
                    if ctl == "augmented-lugre-oracle" and law != "lugre":
                        raise SpecError(f"{source}: controller 'augmented-lugre-oracle' needs "
                                        f"friction_law = 'lugre', got {law!r}")
