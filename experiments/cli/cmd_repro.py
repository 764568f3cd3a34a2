"""``hipsim repro``: the paper's section 5 numbers side by side with the model's.

To add a section, register a function in :data:`SECTIONS` and put the paper's values in
:data:`PAPER`. Output is in the paper's units (mm, mm/s, mm/s^2). See docs/model.md,
section "experiments.cli.cmd_repro".
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # annotations only: the parser must not import JAX (experiments.cli.app)
    import numpy as np

    import ident

NAME = "repro"
HELP = "compare the model with the paper's section 5 numbers (ISO 14242-1 walking cycle)"

DEFAULT_SAMPLES = 2000

# The paper's section 5.1 values (mm, mm/s, mm/s^2; "maximum" is the signed maximum).
PAPER: dict[str, object] = {
    "max_slider_displacement_mm": {
        "m1": [665.58, 660.47, 624.42],
        "m2": [256.58, 251.47, 215.42],
    },
    "max_slider_velocity_mm_s": [275.15, 267.80, 143.97],
    "max_slider_acceleration_mm_s2": [2152.40, 2100.80, 1270.90],
    # section 5.2: maxima of the four torque parts (Fig. 8) and the measured totals (Fig. 11)
    "torque_parts_max_Nmm": {
        "platform": [300.18, 289.79, 267.69],
        "platform_plus_hip_friction": [300.18, 289.79, 267.69],
        "lever": [26.22, 30.97, 26.38],
        "slider": [118.41, 119.30, 115.11],
        "screw": [74.261, 72.69, 44.12],
        "total": [850.0, 806.0, 743.0],
    },
}

# key -> (label, unit) for the text table
LABELS: dict[str, tuple[str, str]] = {
    "max_slider_displacement_mm": ("max slider displacement", "mm"),
    "max_slider_velocity_mm_s": ("max slider velocity", "mm/s"),
    "max_slider_acceleration_mm_s2": ("max slider acceleration", "mm/s^2"),
    "torque_parts_max_Nmm": ("max motor torque part", "N mm"),
}

TORQUE_EXPLANATION = (
    "Torque parts (physical signs: positive is the torque the motor supplies; eq. 14 prints the "
    "platform and slider parts with the opposite sign). 'platform' is the platforms' inertia "
    "alone; the paper's platform part (about 300 N mm) is far above it. "
    "'platform_plus_hip_friction' is the peak magnitude of that inertia plus the eq. 16 "
    "hip-joint and thrust-bearing friction (a magnitude, because of eq. 14's sign): on screws 2 "
    "and 3 it comes within a few percent of the paper's platform part, so that part appears to "
    "include eq. 16 friction; on screw 1 it is about half, which the unknown curve timing (where "
    "the load peaks fall relative to the motion reversals) can explain. The slider part is "
    "dominated by gravity, p/(2 pi) 2 m_L g = "
    "93.6 N mm, and agrees within a few percent. The lever and screw parts scale with the "
    "slider accelerations, whose timing is not public (see above), so they differ by tens of "
    "percent. 'total' compares eqs. 7-16 with the published parameters against the paper's "
    "measured maxima (850, 806, 743 N mm): the model gives far less, and even less than the "
    "sum of the paper's own part maxima; the gap is the spherical, universal, slider and screw "
    "friction that the paper declares (eqs. 11, 13) but never quantifies, which is what "
    "identification estimates from logs."
)

EXPLANATION = (
    "Why they differ: the timing of the ISO 14242-1 angle curves is not public, so the shipped "
    "profile (datasets/README.md) has the standard's exact angle ranges on an assumed "
    "normal-gait phasing. Slider displacements depend only on the angle ranges (and on where "
    "their extremes coincide), so they agree within about 2 % on m1; m2 sits exactly "
    "h1 - h2 = 409 mm lower in both, so its differences are the same in mm and larger in "
    "percent. Velocities and accelerations are the first and second time derivatives of those "
    "curves and depend on their exact timing, so they differ by tens of percent. Nothing here "
    "is tuned to the paper."
)


# --------------------------------------------------------------------------- computation


_ANGLES = []  # the jitted profile.angles, made on first use (this module imports no JAX)


def _angles(profile, t):
    if not _ANGLES:
        import jax

        _ANGLES.append(jax.jit(lambda prof, tt: prof.angles(tt)))
    return _ANGLES[0](profile, t)


def kinematics_curves(params: ident.Params, profile: ident.Profile,
                      n_samples: int = DEFAULT_SAMPLES) -> dict[str, np.ndarray]:
    """Slider motion over one cycle, sampled evenly (end point excluded).

    Args:
        params: manipulator parameters.
        profile: the gait profile.
        n_samples: number of samples over one period.

    Returns:
        dict of numpy arrays in SI: ``t`` (n,) [s], ``L`` (n, 2, 3) [m] (platform, screw),
        ``Ld`` (n, 3) [m/s], ``Ldd`` (n, 3) [m/s^2].

    Raises:
        ident.WorkspaceError: the profile leaves the workspace.
    """
    import numpy as np

    import ident

    if n_samples < 2:
        raise ValueError(f"n_samples: expected >= 2, got {n_samples}")
    t = profile.sample(int(n_samples))
    q, qd, qdd = _angles(profile, t)
    k = ident.inverse_kinematics(params, q, qd, qdd)
    return {"t": np.asarray(t), "L": np.asarray(k.L), "Ld": np.asarray(k.Ld),
            "Ldd": np.asarray(k.Ldd)}


def kinematics_table(params: ident.Params, profile: ident.Profile,
                     n_samples: int = DEFAULT_SAMPLES, curves: dict | None = None) -> dict:
    """Signed maxima over one cycle of slider displacement, velocity and acceleration.

    Args:
        params: manipulator parameters.
        profile: the gait profile.
        n_samples: samples over one period (ignored when ``curves`` is given).
        curves: output of :func:`kinematics_curves`, to avoid computing it twice.

    Returns:
        ``{"max_slider_displacement_mm": {"m1": [3], "m2": [3]},
        "max_slider_velocity_mm_s": [3], "max_slider_acceleration_mm_s2": [3]}``, lists of
        floats per screw 1..3 in mm, mm/s, mm/s^2 (the same keys as :data:`PAPER`).
    """
    c = kinematics_curves(params, profile, n_samples) if curves is None else curves
    mm = 1e3
    return {
        "max_slider_displacement_mm": {
            "m1": (c["L"][:, 0, :].max(axis=0) * mm).tolist(),
            "m2": (c["L"][:, 1, :].max(axis=0) * mm).tolist(),
        },
        "max_slider_velocity_mm_s": (c["Ld"].max(axis=0) * mm).tolist(),
        "max_slider_acceleration_mm_s2": (c["Ldd"].max(axis=0) * mm).tolist(),
    }


def torque_curves(params: ident.Params, profile: ident.Profile,
                  n_samples: int = DEFAULT_SAMPLES) -> dict[str, np.ndarray]:
    """Motor torque parts over one cycle (SI): ``t`` (n,) [s] and each part (n, 3) [N m].

    Parts: ``platform``, ``lever``, ``slider``, ``screw``, ``friction`` (all friction),
    ``friction_hip`` (eq. 16), ``tau`` (total), from :func:`ident.inverse_dynamics`.
    """
    import numpy as np

    import ident

    t = profile.sample(int(n_samples))
    q, qd, qdd = _angles(profile, t)
    r = ident.inverse_dynamics(params, q, qd, qdd, profile.load(t))
    out = {"t": np.asarray(t)}
    for name in ("platform", "lever", "slider", "screw", "friction", "friction_hip", "tau"):
        out[name] = np.asarray(getattr(r, name))
    return out


def torque_table(params: ident.Params, profile: ident.Profile,
                 n_samples: int = DEFAULT_SAMPLES, curves: dict | None = None,
                 torques: dict | None = None) -> dict:
    """Signed maxima per screw of the torque parts over one cycle [N mm].

    Returns:
        ``{"torque_parts_max_Nmm": {"platform", "platform_plus_hip_friction", "lever",
        "slider", "screw", "total": [3 floats]}}``; ``platform_plus_hip_friction`` is a peak
        magnitude, the others signed maxima.
    """
    import numpy as np

    c = torque_curves(params, profile, n_samples) if torques is None else torques
    nmm = 1e3

    def mx(x):
        return (x.max(axis=0) * nmm).tolist()

    return {"torque_parts_max_Nmm": {
        "platform": mx(c["platform"]),
        # peak magnitude: eq. 14 prints this part with the opposite sign, so the paper's
        # "maximum" of it is our most negative value on some screws
        "platform_plus_hip_friction": (np.abs(c["platform"] + c["friction_hip"]).max(axis=0)
                                       * nmm).tolist(),
        "lever": mx(c["lever"]),
        "slider": mx(c["slider"]),
        "screw": mx(c["screw"]),
        "total": mx(c["tau"]),
    }}


# section name -> function (params, profile, n_samples, curves) -> {key: values}
SECTIONS: dict[str, Callable[..., dict]] = {
    "kinematics": kinematics_table,
    "dynamics": torque_table,
}


# --------------------------------------------------------------------------- report


def build_report(computed: dict[str, dict]) -> dict:
    """The JSON report: each computed section, plus ``"paper"`` with the same keys.

    Args:
        computed: section name -> {key: values} (e.g. ``{"kinematics": kinematics_table(...)}``).

    Returns:
        ``{section: {key: values}, ..., "paper": {key: PAPER[key] for every key}}``.
    """
    out = dict(computed)
    paper = {}
    for table in computed.values():
        for key in table:
            if key not in PAPER:
                raise KeyError(f"no paper value for {key!r}: add it to PAPER")
            paper[key] = PAPER[key]
    out["paper"] = paper
    return out


def _flatten(key, ours, paper, label=()):
    if isinstance(ours, dict):
        for sub in ours:
            yield from _flatten(key, ours[sub], paper[sub], label + (sub,))
    else:
        for i, (a, b) in enumerate(zip(ours, paper, strict=True)):
            yield key, label, i + 1, float(a), float(b)


def comparison_rows(report: dict) -> list[dict]:
    """Flat rows ``{key, sub, screw, ours, paper, diff, pct}`` of a :func:`build_report` dict.

    ``diff`` = ours - paper (paper units); ``pct`` = 100 diff / |paper|.
    """
    rows = []
    for name, table in report.items():
        if name == "paper":
            continue
        for key, values in table.items():
            for _key, sub, screw, a, b in _flatten(key, values, report["paper"][key]):
                rows.append({"key": key, "sub": "/".join(sub), "screw": screw, "ours": a,
                             "paper": b, "diff": a - b, "pct": 100.0 * (a - b) / abs(b)})
    return rows


def format_text(report: dict, header: str) -> str:
    """The human-readable comparison table with the explanation."""
    lines = [header, ""]
    lines.append(f"{'quantity':<40} {'screw':>5} {'hipsim':>10} {'paper':>10} "
                 f"{'diff':>9} {'diff %':>8}")
    for r in comparison_rows(report):
        label, unit = LABELS.get(r["key"], (r["key"], ""))
        what = f"{label}{', ' + r['sub'] if r['sub'] else ''} [{unit}]"
        lines.append(f"{what:<40} {r['screw']:>5d} {r['ours']:>10.2f} {r['paper']:>10.2f} "
                     f"{r['diff']:>+9.2f} {r['pct']:>+7.1f}%")
    lines += ["", textwrap.fill(EXPLANATION, width=95)]
    if "dynamics" in report:
        lines += ["", textwrap.fill(TORQUE_EXPLANATION, width=95)]
    return "\n".join(lines)


def write_plots(curves: dict, directory, name: str = "profile") -> list[Path]:
    """Fig. 6-like PNG: slider displacement (both platforms), velocity, acceleration.

    Uses matplotlib's Agg canvas directly (no pyplot, no global backend state).

    Args:
        curves: output of :func:`kinematics_curves` (SI).
        directory: output folder (created if missing).
        name: profile name for the title.

    Returns:
        The written file paths.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    t = curves["t"]
    fig = Figure(figsize=(7.0, 8.0), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax = fig.subplots(3, 1, sharex=True)
    colors = ("C0", "C1", "C2")
    for i in range(3):
        ax[0].plot(t, curves["L"][:, 0, i] * 1e3, color=colors[i], label=f"S1{i + 1} (m1)")
        ax[0].plot(t, curves["L"][:, 1, i] * 1e3, color=colors[i], ls="--",
                   label=f"S2{i + 1} (m2)")
        ax[1].plot(t, curves["Ld"][:, i] * 1e3, color=colors[i], label=f"screw {i + 1}")
        ax[2].plot(t, curves["Ldd"][:, i] * 1e3, color=colors[i], label=f"screw {i + 1}")
    ax[0].set_ylabel("displacement [mm]")
    ax[1].set_ylabel("velocity [mm/s]")
    ax[2].set_ylabel("acceleration [mm/s$^2$]")
    ax[2].set_xlabel("time [s]")
    ax[0].legend(ncol=3, fontsize="small", loc="center right")
    ax[1].legend(ncol=3, fontsize="small")
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.suptitle(f"Slider motion over one cycle ({name})")
    path = d / "repro_slider_kinematics.png"
    fig.savefig(path, dpi=120)
    return [path]


def write_torque_plots(torques: dict, directory, name: str = "profile") -> list[Path]:
    """Fig. 8-like PNG: the four torque parts, the eq. 16 friction and the total, per screw.

    The paper's maxima are marked per screw as dotted lines in the screw's colour: the
    Fig. 8 part maxima on the part panels (the platform part against the platform inertia
    plus the eq. 16 friction, as in the text table) and the measured totals of Fig. 11 on
    the total. The legend sits below the panels, off the curves.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    t = torques["t"]
    paper = PAPER["torque_parts_max_Nmm"]
    panels = [("platform", "(a) moving platform (inertia)", "platform"),
              ("lever", "(b) joint lever", "lever"),
              ("slider", "(c) slider", "slider"), ("screw", "(d) lead screw", "screw"),
              ("friction_hip", "eq. 16 hip joint + thrust bearing friction", None),
              ("tau", "total motor torque", "total")]
    fig = Figure(figsize=(10.0, 8.6), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2, sharex=True).ravel()
    colors = ("C0", "C1", "C2")
    for ax, (key, title, pkey) in zip(axes, panels, strict=True):
        for i in range(3):
            ax.plot(t, torques[key][:, i] * 1e3, color=colors[i], lw=1.2)
            if pkey is not None:
                ax.axhline(paper[pkey][i], color=colors[i], ls=":", lw=1.3)
        what = ("the paper's measured maximum (Fig. 11)" if key == "tau" else
                "the paper's maximum (Fig. 8)" if pkey else None)
        ax.set_title(f"{title}\n" + (f"(dotted: {what})" if what else
                                      "(the paper gives no maximum)"), fontsize="medium")
        ax.set_ylabel("torque [N mm]")
        ax.grid(True, alpha=0.3)
    for ax in axes[-2:]:
        ax.set_xlabel("time [s]")
    handles = [Line2D([], [], color=c, lw=1.2, label=f"screw {i + 1}: hipsim")
               for i, c in enumerate(colors)]
    handles += [Line2D([], [], color=c, ls=":", lw=1.3, label=f"screw {i + 1}: paper's maximum")
                for i, c in enumerate(colors)]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize="small")
    fig.suptitle(f"Contributions to the motor torques ({name})")
    path = d / "repro_torque_parts.png"
    fig.savefig(path, dpi=120)
    return [path]


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true",
                        help="print only the JSON report on stdout")
    parser.add_argument("--plot", metavar="DIR", type=Path, default=None,
                        help="write PNG plots of the slider motion into DIR")
    parser.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                        help=f"samples over one cycle (default {DEFAULT_SAMPLES})")
    parser.add_argument("--profile", default="iso14242-walking",
                        help="built-in profile name or CSV path (default iso14242-walking; the "
                        "paper's numbers are for ISO 14242-1 walking)")
    parser.add_argument("--params", type=Path, default=None,
                        help="parameter JSON (hipsim.params/1); default: the paper's values")


def stdout_is_data(args: argparse.Namespace) -> bool:
    """``--json`` puts the report itself on stdout (``hipsim -q`` leaves it there)."""
    return bool(args.json)


def run(args: argparse.Namespace) -> int:
    import ident

    params = ident.load_params(args.params) if args.params else ident.default_params()
    profile = ident.builtin_profile(args.profile)
    curves = kinematics_curves(params, profile, args.samples)
    torques = torque_curves(params, profile, args.samples)
    computed = {"kinematics": kinematics_table(params, profile, args.samples, curves=curves),
                "dynamics": torque_table(params, profile, args.samples, torques=torques)}
    report = build_report(computed)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        header = (f"hipsim repro: profile {profile.name!r}, {args.samples} samples over one "
                  f"{profile.period:g} s cycle; paper: sections 5.1 and 5.2")
        print(format_text(report, header))
    if args.plot is not None:
        paths = write_plots(curves, args.plot, profile.name)
        paths += write_torque_plots(torques, args.plot, profile.name)
        # in --json mode stdout carries only JSON
        out = sys.stderr if args.json else sys.stdout
        for p in paths:
            print(f"wrote {p}", file=out)
    return 0
