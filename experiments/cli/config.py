"""The pipeline configuration: defaults, TOML overrides, validation before any simulation.

A TOML file may override any default; its tables and keys must be the ones below (an
unknown key is an error naming it and listing the allowed ones). Every value is checked on
load, before anything runs; the [identify] values that ``hipsim identify`` also takes are
checked by :class:`ident.workflow.prepare.PrepConfig` itself, so the CLI, the TOML and the
library share one range per setting (and one name: ``reversal_guard_s`` is
``--reversal-guard-s``, ``prior_rel_std = 0.0`` is ``--prior-rel-std 0``, no prior). Example
files with every key explained ship in ``experiments/configs/`` (``default.toml``,
``quick.toml``, ``precise-reversals.toml``).

.. code-block:: toml

    [generate]              # the synthetic identification log from the simulated rig
    profile = "iso14242-walking"   # built-in name or a CSV path
    cycles = 20
    seed = 0
    friction = "stribeck"   # plant friction law: smooth | stribeck | lugre
    delay = 1               # control delay [samples]
    ideal_sensors = false
    true_params = ""        # optional JSON parameter file of the true rig ("" = calibrated default)

    [identify]
    model = "auto"                 # friction structure: auto | smooth | stribeck | lugre
                                   # (stribeck / lugre: output error at the reversals, after
                                   # the inverse model; auto: stribeck when the log records
                                   # its collection PD, else smooth)
    methods = ["wls", "adam"]      # ls | wls | lm | adam (first one feeds the controller)
    derivatives = "butter"         # butter | kalman
    cutoff_hz = "auto"             # [Hz], or "auto": cross-validated on the fitting cycles
    holdout_cycles = 2             # last cycles of the log kept for validation
    prior_rel_std = 0.0            # Gaussian prior on the nominal (CAD) values, relative std
                                   # (0 = no prior)
    min_screw_speed = 10.0         # [rad/s] fit only samples where every screw turns faster:
                                   # at velocity reversals the plant sticks (Stribeck), which
                                   # the fitted smooth-Coulomb model cannot represent
    reversal_guard_s = 0.0         # [s] also leave out samples this close to a slower one
                                   # (derivative smear at the reversals; 0: none)
    torque_gains = true            # make the three torque calibrations consistent first
    torque_calibration_std = 0.01  # per-motor torque-constant calibration std [1], 0 .. 0.2;
                                   # its common part (/ sqrt 3) goes into the intervals

    [control]
    profile = "iso14242-walking"
    cycles = 3
    bandwidth_hz = 20.0
    damping = 0.7
    uncertainty_samples = 100
    seed = 1

    [export]
    feedforward_points = 1000
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ident.core.errors import HipsimInputError
from ident.fit.solvers import METHODS

__all__ = ["PipelineConfig", "ConfigError", "load_config", "config_to_dict", "config_to_toml",
           "preflight"]


class ConfigError(HipsimInputError):
    """A configuration file or value is invalid (the message names file, table and key)."""


@dataclass(frozen=True)
class GenerateConfig:
    profile: str = "iso14242-walking"
    cycles: int = 20
    seed: int = 0
    friction: str = "stribeck"
    delay: int = 1
    ideal_sensors: bool = False
    true_params: str = ""


@dataclass(frozen=True)
class IdentifyConfig:
    model: str = "auto"
    methods: tuple[str, ...] = ("wls", "adam")
    derivatives: str = "butter"
    cutoff_hz: float | str = "auto"
    holdout_cycles: int = 2
    prior_rel_std: float = 0.0
    min_screw_speed: float = 10.0
    reversal_guard_s: float = 0.0
    torque_gains: bool = True
    torque_calibration_std: float = 0.01


@dataclass(frozen=True)
class ControlConfig:
    profile: str = "iso14242-walking"
    cycles: int = 3
    bandwidth_hz: float = 20.0
    damping: float = 0.7
    uncertainty_samples: int = 100
    seed: int = 1


@dataclass(frozen=True)
class ExportConfig:
    feedforward_points: int = 1000


@dataclass(frozen=True)
class PipelineConfig:
    """All settings of ``hipsim pipeline`` (see the module docstring for the TOML form)."""

    generate: GenerateConfig = field(default_factory=GenerateConfig)
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    export: ExportConfig = field(default_factory=ExportConfig)


_SECTIONS = {
    "generate": GenerateConfig,
    "identify": IdentifyConfig,
    "control": ControlConfig,
    "export": ExportConfig,
}
_CHOICES = {
    ("generate", "friction"): ("smooth", "stribeck", "lugre"),
    ("identify", "derivatives"): ("butter", "kalman"),
    ("identify", "model"): ("auto", "smooth", "stribeck", "lugre"),
}
_FLOAT_LISTS: set[tuple[str, str]] = set()


def _coerce(src, section, key, value, default):
    where = f"{src}: [{section}] {key}"
    if (section, key) == ("identify", "cutoff_hz"):
        if value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number [Hz] or \"auto\", got {value!r}")
        return float(value)
    if (section, key) in _FLOAT_LISTS:
        ok = isinstance(value, list) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok:
            raise ConfigError(f"{where}: expected a list of numbers, got {value!r}")
        return tuple(float(v) for v in value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{where}: expected a list of strings, got {value!r}")
        return tuple(value)
    raise ConfigError(f"{where}: unsupported value {value!r}")  # pragma: no cover


def _validate(cfg: PipelineConfig, src: str) -> None:
    g, i, c, e = cfg.generate, cfg.identify, cfg.control, cfg.export

    def bad(section, key, msg):
        raise ConfigError(f"{src}: [{section}] {key}: {msg}")

    for (section, key), choices in _CHOICES.items():
        v = getattr(getattr(cfg, section), key)
        if v not in choices:
            bad(section, key, f"expected one of {list(choices)}, got {v!r}")
    if g.cycles < 1:
        bad("generate", "cycles", f"expected >= 1, got {g.cycles}")
    if g.delay < 0:
        bad("generate", "delay", f"expected >= 0 samples, got {g.delay}")
    if g.true_params and not Path(g.true_params).is_file():
        bad("generate", "true_params", f"file not found: {g.true_params}")
    if not 0 <= g.seed < 2**63:
        bad("generate", "seed", f"expected an integer in 0 .. 2**63 - 1, got {g.seed}")
    if not i.methods:
        bad("identify", "methods", "expected at least one method")
    for m in i.methods:
        if m not in METHODS:
            bad("identify", "methods", f"unknown method {m!r}; expected some of {list(METHODS)}")
    dup = sorted({m for m in i.methods if i.methods.count(m) > 1})
    if dup:
        bad("identify", "methods", f"{dup} listed more than once; each method runs once")
    if i.holdout_cycles < 1 or i.holdout_cycles >= g.cycles:
        bad("identify", "holdout_cycles",
            f"expected 1 <= holdout_cycles < generate.cycles = {g.cycles}, got {i.holdout_cycles}")
    if not (math.isfinite(i.prior_rel_std) and 0 <= i.prior_rel_std <= 10):
        bad("identify", "prior_rel_std", f"expected a finite relative std in 0 .. 10 (0 = no "
            f"prior), got {i.prior_rel_std}")
    _check_prep(i, bad)
    if c.cycles < 1:
        bad("control", "cycles", f"expected >= 1, got {c.cycles}")
    # the PD gains are designed from bandwidth and damping (ctrl.gains): K_p = M w_n^2 and
    # K_d = 2 zeta M w_n are positive exactly when both are
    if not 0 < c.bandwidth_hz <= 100:
        bad("control", "bandwidth_hz",
            f"expected 0 < bandwidth <= 100 Hz (the PD gains follow from it; 1 kHz sampling "
            f"with a delay leaves no margin above ~100 Hz), got {c.bandwidth_hz}")
    if not 0 < c.damping < 1:
        bad("control", "damping", f"expected a damping ratio in (0, 1), got {c.damping}")
    if c.uncertainty_samples < 0:
        bad("control", "uncertainty_samples", f"expected >= 0, got {c.uncertainty_samples}")
    if e.feedforward_points < 2:
        bad("export", "feedforward_points", f"expected >= 2, got {e.feedforward_points}")


# [identify] keys that are PrepConfig fields of the same name: their ranges live there only
_PREP_KEYS = ("derivatives", "cutoff_hz", "holdout_cycles", "min_screw_speed",
              "reversal_guard_s", "torque_gains", "torque_calibration_std")


def _check_prep(i: IdentifyConfig, bad) -> None:
    """The [identify] values that :class:`ident.workflow.prepare.PrepConfig` holds, checked by
    PrepConfig itself (one range per setting for the CLI, the TOML and the library)."""
    from ident.workflow.prepare import PrepConfig

    try:
        PrepConfig(**{k: getattr(i, k) for k in _PREP_KEYS})
    except ValueError as err:
        msg = str(err)
        key = next((k for k in _PREP_KEYS if msg.startswith(f"PrepConfig.{k}:")), "")
        bad("identify", key or "?", msg.split(": ", 1)[1] if key else msg)


def load_config(path: str | Path | None = None) -> PipelineConfig:
    """Defaults, overridden by a TOML file if given; validated.

    Raises:
        ConfigError: unreadable TOML, unknown table or key, wrong type or bad value.
    """
    if path is None:
        cfg = PipelineConfig()
        _validate(cfg, "<defaults>")
        return cfg
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as err:
        raise ConfigError(f"{path}: cannot read ({err.strerror})") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML ({err})") from None
    src = str(path)
    sections = {}
    for name, table in raw.items():
        if name not in _SECTIONS:
            raise ConfigError(f"{src}: unknown table [{name}]; expected {sorted(_SECTIONS)}")
        if not isinstance(table, dict):
            raise ConfigError(f"{src}: {name} must be a table [{name}]")
        cls = _SECTIONS[name]
        defaults = cls()
        allowed = [f.name for f in dataclasses.fields(cls)]
        values = {}
        for key, value in table.items():
            if key not in allowed:
                raise ConfigError(f"{src}: [{name}] unknown key {key!r}; allowed: {allowed}")
            values[key] = _coerce(src, name, key, value, getattr(defaults, key))
        sections[name] = cls(**values)
    cfg = PipelineConfig(**sections)
    _validate(cfg, src)
    return cfg


def config_to_dict(cfg: PipelineConfig) -> dict:
    """Plain dict (lists for tuples) for saving beside a run's outputs."""
    d = dataclasses.asdict(cfg)
    for table in d.values():
        for k, v in table.items():
            if isinstance(v, tuple):
                table[k] = list(v)
    return d


def preflight(cfg: PipelineConfig, src: str = "<config>") -> None:
    """Checks that need the model: both profiles load and stay inside the workspace.

    Raises:
        ConfigError: naming the table, key and the workspace problem (sample, leg, margin).
    """
    import ident  # deferred: keeps ``load_config`` importable without JAX start-up

    params = ident.default_params()
    if cfg.generate.true_params:
        params = ident.load_params(cfg.generate.true_params)
    for section in ("generate", "control"):
        name = getattr(cfg, section).profile
        try:
            prof = ident.builtin_profile(name)
        except (ValueError, FileNotFoundError) as err:
            raise ConfigError(f"{src}: [{section}] profile: {err}") from None
        t = prof.sample(2000)
        q, _, _ = prof.angles(t)
        rep = ident.check_workspace(params, q, what=f"profile {name!r}")
        if not rep.ok:
            raise ConfigError(f"{src}: [{section}] profile: {rep.message}")


def config_to_toml(cfg: PipelineConfig) -> str:
    """The configuration as TOML text that :func:`load_config` reads back to ``cfg``.

    One table per section in the dataclass order, every key with its value (strings quoted,
    lists inline); a key whose value is None (TOML has no null) is written as a comment and
    so keeps its default on reading. ``hipsim pipeline --print-config`` prints this.
    """
    import json

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return repr(v) if math.isfinite(v) else ("nan" if v != v else
                                                     ("inf" if v > 0 else "-inf"))
        if isinstance(v, str):
            return json.dumps(v)  # a JSON string is a TOML basic string
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        raise TypeError(f"config value {v!r}: no TOML form for {type(v).__name__}")

    lines = ["# hipsim pipeline configuration (hipsim pipeline --print-config); "
             "read back with --config FILE"]
    for section, table in config_to_dict(cfg).items():
        lines += ["", f"[{section}]"]
        for k, v in table.items():
            lines.append(f"# {k}: not set (the default)" if v is None else f"{k} = {value(v)}")
    return "\n".join(lines) + "\n"
