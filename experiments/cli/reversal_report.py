"""Report of the reversal-friction identification (:func:`ctrl.sysid.reversal.identify_reversals`).

:func:`reversal_markdown` writes the "Friction at the reversals (output error)" section of
``report.md``; :func:`plot_reversals` the zoom on one reversal per screw in the held-out
validation (``reversals.png``); :func:`plot_friction_curve` the static screw friction torque
against the screw speed (``friction.png``); :func:`reversal_json` a plain-JSON summary
(schema :data:`SCHEMA`). Figures are written atomically (a temporary file in the target's
folder, then ``os.replace``), as ``experiments.cli.identify_report`` writes validation.png.

Truth, where given (a synthetic log: ``log.meta["true_params"]`` and
``log.meta["extra"]["plant"]``), is the true rig mapped into the fitted structure: the
slider Coulomb force and viscous coefficient folded into the screw terms (times the lead per
radian p / 2 pi, squared for the viscous one), the smooth-sign width the plant's
``sign_width``.
"""

from __future__ import annotations

import functools
import io
import math
from pathlib import Path

import numpy as np

__all__ = [
    "SCHEMA",
    "PAPER_REVERSAL_ERROR_PCT",
    "reversal_markdown",
    "reversal_json",
    "plot_reversals",
    "plot_friction_curve",
    "true_values",
]

SCHEMA = "hipsim.reversal/1"
"""Schema name of :func:`reversal_json`."""

PAPER_REVERSAL_ERROR_PCT = (19.0, 27.0)
"""[%] error of the paper's own model around the velocity reversal at 0.55 s of the ISO
14242-1 cycle, as a share of the peak torque (lowest, highest screw)."""

_HALF_S = 0.05
"""[s] half-width of the reversal zoom (the +-50 ms of ``ctrl.sysid.reversal``)."""

_V_RANGE = 40.0
"""[rad/s] screw-speed range of the friction curves."""

_V_ZOOM = 10.0
"""[rad/s] screw-speed range of their zoom."""

_WORDS = {
    "screw_coulomb": ("screw {i} Coulomb level", "N m"),
    "screw_stribeck": ("screw {i} Stribeck excess (breakaway above Coulomb)", "N m"),
    "screw_viscous": ("screw {i} viscous coefficient", "N m s/rad"),
    "screw_stribeck_velocity": ("Stribeck velocity (all screws)", "rad/s"),
    "screw_width": ("smooth-sign width (all screws)", "rad/s"),
    "lugre_sigma0": ("LuGre bristle stiffness sigma0 (all screws)", "N m/rad"),
    "lugre_sigma1": ("LuGre bristle damping sigma1 (all screws)", "N m s/rad"),
}


# ------------------------------------------------------------------------------- helpers


def _split(name: str) -> tuple[str, int | None]:
    """'field[i]' -> ('field', i); 'field' -> ('field', None)."""
    if name.endswith("]") and "[" in name:
        field, rest = name[:-1].split("[", 1)
        return field, int(rest)
    return name, None


def _words(name: str) -> str:
    """A parameter name in words with its unit, e.g. 'screw 1 Coulomb level [N m]'."""
    field, index = _split(name)
    if field in _WORDS:
        text, unit = _WORDS[field]
        text = text.format(i=(index + 1) if index is not None else "")
    else:
        from ident.model.params import FIELD_DOCS

        unit = FIELD_DOCS[field][0] if field in FIELD_DOCS else "?"
        text = field.replace("_", " ") + (f" {index + 1}" if index is not None else "")
    return f"{text} [{unit}]"


def _finite(x) -> float | None:
    """float(x), or None where x is None or not finite."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _plain(x):
    """``x`` as plain JSON (numpy to lists and numbers, non-finite floats to None)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return _finite(x)
    if isinstance(x, str) or x is None:
        return x
    a = np.asarray(x)
    if a.dtype.kind in "fiub":
        return _plain(a.tolist()) if a.ndim else _plain(a.item())
    return str(x)


def _f3(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).reshape(-1)


def _pct(x, digits: int = 2) -> str:
    """A ratio [1] as '12.34 %' ('-' where not finite)."""
    x = _finite(x)
    return "-" if x is None else f"{100 * x:.{digits}f} %"


def _pct3(a, scale: float = 100.0, digits: int = 2) -> str:
    """(3,) values as 'a, b, c %' (scaled; '-' for a non-finite entry)."""
    out = []
    for x in _f3(a):
        out.append("-" if not math.isfinite(x) else f"{scale * x:.{digits}f}")
    return ", ".join(out) + " %"


def _code_name(code) -> tuple[int | None, str | None]:
    if code is None:
        return None, None
    from ident.fit.codes import IdentCode

    try:
        c = IdentCode(int(code))
        return int(c), c.name
    except ValueError:
        return int(code), None


def _write_figure(fig, path) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically (overwriting)."""
    from ident.core.atomic import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    return atomic_write_bytes(Path(path), buf.getvalue(), overwrite=True)


def _margins(fig, left, right, top, bottom, wspace, hspace) -> None:
    """Fixed subplot margins, given in inches (spacing as fractions of the mean axes size):
    what ``tight_layout`` chose for the default run's figures, set without it (it measures
    every tick label: 0.33 s of the two reversal figures' 0.6-0.8 s)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, top=1 - top / h,
                        bottom=bottom / h, wspace=wspace, hspace=hspace)


def _subplots(*grid, figsize, **kwargs):
    """(figure, axes) on matplotlib's Agg canvas without pyplot (0.13 s to import, and a
    global figure registry to close), for drawing in any thread."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(*grid, **kwargs)


def _oe_labels(rr) -> list[str]:
    """Validation labels of the output-error model(s): the structure's first, then others."""
    keys = [k for k in (rr.validation or {}) if k != "inverse model"]
    return sorted(keys, key=lambda k: (k != rr.structure, k))


def true_values(true_params=None, true_plant=None) -> dict:
    """The true values of the output-error parameters (slider friction folded in).

    Args:
        true_params: the rig's true :class:`~ident.model.params.Params` (default
            ``true_plant.params``).
        true_plant: its :class:`~ctrl.rig.plant.PlantConfig` (smooth-sign width and LuGre
            values), or None.

    Returns:
        name -> value [SI] for ``screw_coulomb[i]``, ``screw_stribeck[i]``,
        ``screw_viscous[i]``, ``screw_stribeck_velocity`` and, with a plant,
        ``screw_width`` (its ``sign_width``; the Params width for the ``smooth`` law) and,
        for a ``lugre`` plant, ``lugre_sigma0`` / ``lugre_sigma1`` (screw 1's; also per
        screw as ``lugre_sigma0[i]``). Empty when neither is given.
    """
    if true_params is None and true_plant is not None:
        true_params = true_plant.params
    if true_params is None:
        return {}
    from ident.model.transmission import lead_per_radian

    p = true_params
    c = float(lead_per_radian(p))
    fc = _f3(p.screw_coulomb) + c * _f3(p.slider_coulomb)
    b = _f3(p.screw_viscous) + c * c * _f3(p.slider_viscous)
    out = {}
    for i in range(3):
        out[f"screw_coulomb[{i}]"] = float(fc[i])
        out[f"screw_stribeck[{i}]"] = float(_f3(p.screw_stribeck)[i])
        out[f"screw_viscous[{i}]"] = float(b[i])
    out["screw_stribeck_velocity"] = float(np.asarray(p.screw_stribeck_velocity))
    if true_plant is not None:
        law = getattr(true_plant, "friction_law", "stribeck")
        out["screw_width"] = float(np.asarray(p.screw_width if law == "smooth"
                                              else true_plant.sign_width))
        if law == "lugre":
            for key in ("lugre_sigma0", "lugre_sigma1"):
                s = _f3(getattr(true_plant, key))
                out[key] = float(s[0])
                for i in range(3):
                    out[f"{key}[{i}]"] = float(s[i])
    return out


# ------------------------------------------------------------------------------ markdown


def _oe_table(rr, truth: dict) -> list[str]:
    from ctrl.sysid.output_error import IDENTIFIABLE_REL_STD

    oe = rr.oe
    held = set(oe.held)
    head = ("| parameter | estimate | std | 95 % interval | relative Cramer-Rao std "
            "(Fisher test) |")
    sep = "|---|---|---|---|---|"
    if truth:
        head += " truth | inside 95 % |"
        sep += "---|---|"
    lines = [head, sep]
    n_in = n_truth = 0
    for n, v, s, cr in zip(oe.names, _f3(oe.values), _f3(oe.std), _f3(oe.rel_std_cr),
                           strict=True):
        crs = "-" if not math.isfinite(cr) else f"{100 * cr:.3g} %"
        row = f"| {_words(n)} (`{n}`) |"
        inside = None
        if n in held:
            row += (f" {v:.6g} (start value) | held: not identifiable from this log | - | "
                    f"{crs} (> {100 * IDENTIFIABLE_REL_STD:g} %) |")
        elif not math.isfinite(s):
            row += f" {v:.6g} | - | - | {crs} |"
        else:
            lo, hi = v - 1.96 * s, v + 1.96 * s
            row += f" {v:.6g} | {s:.3g} | [{lo:.5g}, {hi:.5g}] | {crs} |"
        if truth:
            t = truth.get(n)
            if t is None:
                row += " - | - |"
            else:
                if n not in held and math.isfinite(s):
                    inside = abs(v - t) <= 1.96 * s
                    n_truth += 1
                    n_in += bool(inside)
                row += (f" {t:.6g} | "
                        f"{'-' if inside is None else ('yes' if inside else 'no')} |")
        lines.append(row)
    if truth and n_truth:
        lines += ["", f"{n_in} of {n_truth} truths of the fitted parameters inside the 95 % "
                  "interval (truth: the simulated rig, the slider Coulomb force folded into "
                  "the screw level, the smooth-sign width the plant's)."]
    return lines


def _validation_table(rr) -> list[str]:
    lines = ["| model | samples | NRMS overall | NRMS within +-50 ms of reversals, screw "
             "1, 2, 3 | largest reversal error, % of peak torque, screw 1, 2, 3 |",
             "|---|---|---|---|---|"]
    for k, v in rr.validation.items():
        lines.append(f"| {k} | {int(v.n_samples)} | {_pct(v.nrms_total)} | "
                     f"{_pct3(v.nrms_reversal)} | {_pct3(v.reversal_max_pct, scale=1.0, digits=1)}"
                     " |")
    return lines


def _max_finite(a) -> float | None:
    a = _f3(a)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _paper_sentence(rr) -> str:
    lo, hi = PAPER_REVERSAL_ERROR_PCT
    parts = []
    for k, v in rr.validation.items():
        m = _max_finite(v.reversal_max_pct)
        if m is not None:
            parts.append(f"{m:.1f} % ({k})")
    if not parts:
        return ("No reversal in the held-out cycles: no comparison with the paper's own model "
                f"(which misses the torque by {lo:g}-{hi:g} % of the peak torque around the "
                "reversal at 0.55 s of the ISO cycle).")
    return (f"The paper's own model misses the measured torque by {lo:g}-{hi:g} % of the peak "
            "torque around the reversal at 0.55 s of the ISO cycle; here the largest error "
            f"within +-50 ms of any reversal, over the three screws, is {', '.join(parts)} "
            "(another rig and log: a comparison of magnitude, not like for like).")


def reversal_markdown(rr, true_params=None, true_plant=None) -> str:
    """The "Friction at the reversals (output error)" section of report.md.

    Args:
        rr: a :class:`ctrl.sysid.reversal.ReversalRun` (or an object with its fields).
        true_params: the rig's true :class:`~ident.model.params.Params`, or None: adds a
            truth column and "inside 95 %" (see :func:`true_values`).
        true_plant: the rig's :class:`~ctrl.rig.plant.PlantConfig` (true width and LuGre
            values), or None.

    Returns:
        Markdown text, ending with a newline.
    """
    inv = rr.inverse
    cfg = dict(getattr(inv, "config", None) or {})
    m0 = inv.methods[0] if getattr(inv, "methods", None) else "the inverse model"
    gain = ", ".join(f"{g:.5f}" for g in _f3(rr.torque_gain))
    rstd = ", ".join(f"{1e3 * s:.2f}" for s in _f3(rr.replay_std))
    speed = cfg.get("min_screw_speed_rad_s")
    hold = cfg.get("holdout_cycles")
    lines = ["## Friction at the reversals (output error)", ""]
    para = (f"The log's collection PD (gains and velocity filter from the sidecar) was "
            f"replayed over the logged encoder angles and reference: it reproduces the logged "
            f"torques up to the torque noise ({rstd} mN m residual std per motor) and gives "
            f"each torque measurement's gain against the command it measured ({gain}); the "
            f"torques were divided by these replayed gains. The inverse model ({m0}: "
            "inertias, load terms, Coulomb and viscous friction with a fixed smooth-sign "
            "width) was fitted on the fast samples"
            + (f" (every screw faster than {float(speed):g} rad/s)" if speed is not None
               else "") + ".")
    if rr.oe is not None:
        fitted = ", ".join(f"`{n}`" for n in rr.oe.names)
        para += (f" Output error then simulated that model under the same PD, reference and "
                 f"measured load on {int(rr.oe.n_windows)} windows around the reversals of "
                 f"the training cycles, fitting the `{rr.structure}` structure ({fitted}), the "
                 "Coulomb levels with the inverse-model estimates as a prior; the std is the "
                 "cluster-robust one over windows (with the inverse model's uncertainty "
                 "propagated), and a parameter whose relative Cramer-Rao std exceeds the "
                 "Fisher test's limit is held at its start value.")
    else:
        para += " No output-error stage (structure `smooth`: the inverse model alone)."
    if rr.validation:
        which = "Both models were" if rr.oe is not None else "The model was"
        para += (f" {which} then validated by free-run simulation of the "
                 + (f"{int(hold)} " if hold is not None else "")
                 + "held-out cycle(s) under the log's PD, reference and measured load, "
                 "against the measured torque.")
    lines += [para, ""]
    if rr.oe is not None:
        truth = true_values(true_params, true_plant)
        lines += _oe_table(rr, truth) + [""]
        code, name = _code_name(rr.oe.code)
        rms = ", ".join(f"{1e3 * x:.2f}" for x in _f3(rr.oe.rms))
        msg = str(rr.oe.message)
        if "Jacobian" not in msg:
            msg += f" ({int(rr.oe.iterations)} Jacobian evaluations)"
        from ctrl.sysid.output_error import JACOBIAN_TEXT

        jac = getattr(rr.oe, "jacobian", None)
        how = f" Jacobians: {JACOBIAN_TEXT.get(jac, jac)}." if jac else ""
        lines += [f"Fit (code {name or code}, {float(rr.oe.elapsed_s):.1f} s): {msg}.{how} "
                  f"RMS command residual per screw at the estimate: {rms} mN m.", ""]
    if rr.validation:
        lines += ["### Held-out validation by simulation", ""] + _validation_table(rr)
        lines += ["", _paper_sentence(rr), ""]
    else:
        lines += ["No held-out cycles: no validation by simulation.", ""]
    if rr.notes:
        lines += ["Notes:", ""] + [f"- {n}" for n in rr.notes] + [""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- JSON


def reversal_json(rr) -> dict:
    """Plain-JSON summary of a reversal run (schema :data:`SCHEMA`; no NaN: None).

    Args:
        rr: a :class:`ctrl.sysid.reversal.ReversalRun`.

    Returns:
        dict with ``schema``, ``structure``, the output-error fit (``names``, ``values``,
        ``std``, ``rel_std_cr`` [1], ``held``, ``code`` (int), ``code_name``, ``message``,
        ``iterations``, ``jacobian`` (how the Jacobians were taken: ``"central"``,
        ``"exact"`` or ``"fd"``), ``n_windows``, ``elapsed_s`` [s], ``rms`` [N m]; None /
        empty for
        ``smooth``), ``model`` (the identified static screw friction and LuGre values, SI),
        ``torque_gain`` [1], ``replay_std`` [N m], ``validation`` (label -> ``n_samples``,
        ``nrms_total``, ``nrms``, ``nrms_reversal`` [1], ``reversal_max_pct`` [%]),
        ``timings`` [s] and ``notes``. Every float is finite or None.
    """
    oe = rr.oe
    out = {"schema": SCHEMA, "structure": rr.structure}
    if oe is not None:
        code, name = _code_name(oe.code)
        out.update(names=list(oe.names), values=_plain(_f3(oe.values)),
                   std=_plain(_f3(oe.std)), rel_std_cr=_plain(_f3(oe.rel_std_cr)),
                   held=list(oe.held), code=code, code_name=name, message=str(oe.message),
                   iterations=int(oe.iterations), jacobian=getattr(oe, "jacobian", None),
                   n_windows=int(oe.n_windows),
                   elapsed_s=_finite(oe.elapsed_s),
                   rms=_plain(_f3(oe.rms)) if getattr(oe, "rms", None) is not None else None)
    else:
        out.update(names=[], values=[], std=[], rel_std_cr=[], held=[], code=None,
                   code_name=None, message="no output-error stage (structure 'smooth')",
                   iterations=0, jacobian=None, n_windows=0, elapsed_s=None, rms=None)
    p = rr.params
    model = {k: _plain(np.asarray(getattr(p, k))) for k in (
        "screw_coulomb", "screw_stribeck", "screw_stribeck_velocity", "screw_width",
        "screw_viscous")}
    plant = rr.plant
    if plant is not None:
        model["friction_law"] = str(getattr(plant, "friction_law", ""))
        for k in ("lugre_sigma0", "lugre_sigma1"):
            if getattr(plant, k, None) is not None:
                model[k] = _plain(np.asarray(getattr(plant, k)))
    out["model"] = model
    out["torque_gain"] = _plain(_f3(rr.torque_gain))
    out["replay_std"] = _plain(_f3(rr.replay_std))
    out["validation"] = {
        str(k): {"n_samples": int(v.n_samples), "nrms_total": _finite(v.nrms_total),
                 "nrms": _plain(_f3(v.nrms)), "nrms_reversal": _plain(_f3(v.nrms_reversal)),
                 "reversal_max_pct": _plain(_f3(v.reversal_max_pct))}
        for k, v in (rr.validation or {}).items()}
    out["timings"] = _plain(dict(rr.timings or {}))
    out["notes"] = [str(n) for n in (rr.notes or ())]
    return out


# ------------------------------------------------------------------------------- figures


def _reversals_of(speed) -> np.ndarray:
    """Indices k where the speed (n,) changes sign between k - 1 and k."""
    s = np.signbit(np.asarray(speed, dtype=np.float64))
    return np.nonzero(s[1:] != s[:-1])[0] + 1


def _worst_reversal(v, i: int, half_s: float) -> int | None:
    """Index of the reversal of screw ``i`` in SimValidation ``v`` with the largest |error|
    within +-``half_s`` (None when there is none)."""
    t = np.asarray(v.t, dtype=np.float64)
    e = np.abs(np.asarray(v.measured)[:, i] - np.asarray(v.simulated)[:, i])
    best, worst = None, -1.0
    for k in _reversals_of(np.asarray(v.screw_speed)[:, i]):
        w = np.abs(t - t[k]) <= half_s
        m = float(np.max(e[w]))
        if m > worst:
            best, worst = int(k), m
    return best


def plot_reversals(rr, path) -> Path:
    """reversals.png: one reversal per screw in the held-out validation, +-50 ms.

    For each screw (column) the reversal with the largest |error| of the inverse model;
    top: measured torque and the simulated torques of the inverse and output-error models
    [N m]; bottom: their residuals (measured - simulated) [mN m]; time [ms] from the
    reversal (the sign change of the filtered screw speed).

    Args:
        rr: a :class:`ctrl.sysid.reversal.ReversalRun`.
        path: the PNG's path (its folder must exist); an existing file is replaced.

    Returns:
        ``path`` as a Path.
    """
    val = rr.validation or {}
    inv = val.get("inverse model")
    if inv is None:
        fig, ax = _subplots(figsize=(6, 2))
        ax.text(0.5, 0.5, "no validation data", ha="center", va="center")
        ax.set_axis_off()
        return _write_figure(fig, path)
    models = [("inverse model", inv, "C0")] + [
        (k, val[k], f"C{j + 1}") for j, k in enumerate(_oe_labels(rr))]
    fig, axes = _subplots(2, 3, figsize=(16, 6.5), sharex="col",
                          gridspec_kw={"height_ratios": [3, 2]})
    t_inv = np.asarray(inv.t, dtype=np.float64)
    for i in range(3):
        top, bot = axes[0, i], axes[1, i]
        k = _worst_reversal(inv, i, _HALF_S)
        if k is None:
            top.text(0.5, 0.5, f"no reversal of screw {i + 1}\nin the held-out cycles",
                     ha="center", va="center", transform=top.transAxes)
            top.set_title(f"screw {i + 1}")
            bot.set_xlabel("t - t_reversal [ms]")
            continue
        t_r = t_inv[k]
        w = np.abs(t_inv - t_r) <= _HALF_S
        top.plot(1e3 * (t_inv[w] - t_r), np.asarray(inv.measured)[w, i], color="k",
                 lw=0.8, label="measured", zorder=3)
        for label, v, color in models:
            t = np.asarray(v.t, dtype=np.float64)
            wv = np.abs(t - t_r) <= _HALF_S
            tm = 1e3 * (t[wv] - t_r)
            sim = np.asarray(v.simulated)[wv, i]
            res = np.asarray(v.measured)[wv, i] - sim
            rms = float(np.sqrt(np.mean(res**2))) if res.size else math.nan
            top.plot(tm, sim, color=color, lw=1.6, ls="--" if label == "inverse model"
                     else "-", label=f"simulated, {label}", zorder=2)
            bot.plot(tm, 1e3 * res, color=color, lw=0.9,
                     label=f"{label} (RMS {1e3 * rms:.1f} mN m)")
        for ax in (top, bot):
            ax.axvline(0.0, color="0.6", lw=0.6, ls=":")
            ax.grid(True, lw=0.3, alpha=0.5)
        bot.axhline(0.0, color="0.6", lw=0.6)
        top.set_title(f"screw {i + 1}: reversal at t = {t_r:.3f} s")
        top.set_ylabel(f"tau{i + 1} [N m]")
        bot.set_ylabel(f"residual tau{i + 1} [mN m]")
        bot.set_xlabel("t - t_reversal [ms]")
        bot.set_xlim(-1e3 * _HALF_S, 1e3 * _HALF_S)
        bot.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=1,
                   frameon=False)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    for ax in axes[0]:
        h, lab = ax.get_legend_handles_labels()
        if len(h) > len(handles):
            handles, labels = h, lab
    fig.suptitle("Held-out validation by free-run simulation: the reversal with the largest "
                 "inverse-model error per screw", fontsize=10, y=0.995)
    if handles:
        fig.legend(handles, labels, loc="upper center", ncol=len(handles), fontsize=8,
                   frameon=False, bbox_to_anchor=(0.5, 0.965))
    # below the residuals: their x label, then a legend row per model
    _margins(fig, 0.8, 0.15, 1.0, 0.77 + 0.14 * len(models), wspace=0.175, hspace=0.095)
    return _write_figure(fig, path)


@functools.lru_cache(maxsize=1)
def _stribeck_jit():
    """``ident.model.friction.stribeck`` jitted: one program for the curves (op by op, each
    of its seven operations compiled a program of its own on the first figure)."""
    import jax

    from ident.model.friction import stribeck

    return jax.jit(stribeck)


def _static_curve(v, p, width, lugre: bool = False, slider_width=None) -> np.ndarray:
    """Static friction torque (len(v), 3) [N m] at the motor of Params ``p`` at screw speeds
    v [rad/s]: the screw law with smooth-sign width ``width`` [rad/s] (``lugre``: the LuGre
    steady state sign(v) g(v) + b v) plus the slider Coulomb and viscous terms folded in,
    their sign width ``slider_width`` [rad/s of screw speed] (default the Params'
    ``slider_width`` / (p / 2 pi))."""
    from ident.model.transmission import lead_per_radian

    c = float(lead_per_radian(p))
    fc, fs, b = _f3(p.screw_coulomb), _f3(p.screw_stribeck), _f3(p.screw_viscous)
    fsl, bsl = _f3(p.slider_coulomb), _f3(p.slider_viscous)
    vs = float(np.asarray(p.screw_stribeck_velocity))
    w = float(width)
    wsl = float(np.asarray(p.slider_width)) / c if slider_width is None else float(slider_width)
    out = np.empty((len(v), 3))
    for i in range(3):
        if lugre:
            screw = (fc[i] + fs[i] * np.exp(-(v / vs) ** 2)) * np.sign(v) + b[i] * v
        else:
            screw = np.asarray(_stribeck_jit()(v, fc[i], fs[i], vs, b[i], w))
        out[:, i] = screw + c * fsl[i] * np.tanh(v / wsl) + c * c * bsl[i] * v
    return out


def plot_friction_curve(rr, path, true_params=None, true_plant=None) -> Path:
    """friction.png: the static screw friction torque against the screw speed, per screw.

    Top row: v in [-40, 40] rad/s; bottom row: zoom to [-10, 10] rad/s. Curves: the fitted
    model ``rr.params`` ((fc + fs exp(-(v/vs)^2)) tanh(v/w) + b v, its smooth-sign width;
    a LuGre model's steady state with sign(v)), the inverse model (the first method's
    params, its width, Stribeck zero) dashed, and the truth when given (the slider Coulomb
    and viscous terms folded in, the plant's ``sign_width``).

    Args:
        rr: a :class:`ctrl.sysid.reversal.ReversalRun`.
        path: the PNG's path (its folder must exist); an existing file is replaced.
        true_params: the rig's true :class:`~ident.model.params.Params`, or None.
        true_plant: its :class:`~ctrl.rig.plant.PlantConfig`, or None.

    Returns:
        ``path`` as a Path.
    """
    v = np.linspace(-_V_RANGE, _V_RANGE, 2001)
    vz = np.linspace(-_V_ZOOM, _V_ZOOM, 2001)
    curves = []
    fit_law = getattr(rr.plant, "friction_law", "smooth") if rr.plant is not None else "smooth"
    if rr.oe is not None:
        p = rr.params
        lug = fit_law == "lugre"
        curves.append((f"fitted, {rr.structure}" + (" (steady state)" if lug else ""),
                       p, float(np.asarray(p.screw_width)), lug, None,
                       dict(color="C1", lw=1.4, ls="-")))
    inv = rr.inverse
    if getattr(inv, "methods", None):
        pi = inv.fits[inv.methods[0]].params
        pi = pi.replace(screw_stribeck=np.zeros(3))
        curves.append((f"inverse model ({inv.methods[0]})", pi,
                       float(np.asarray(pi.screw_width)), False, None,
                       dict(color="C0", lw=1.2, ls="--")))
    if true_params is None and true_plant is not None:
        true_params = true_plant.params
    if true_params is not None:
        law = getattr(true_plant, "friction_law", "stribeck") if true_plant is not None \
            else "smooth"
        tw = (float(np.asarray(true_plant.sign_width)) if true_plant is not None
              and law != "smooth" else float(np.asarray(true_params.screw_width)))
        curves.append(("truth" + (" (LuGre steady state)" if law == "lugre" else "")
                       + (" (its Params width: no plant given)" if true_plant is None else ""),
                       true_params, tw, law == "lugre", tw if law != "smooth" else None,
                       dict(color="0.55", lw=4.0, ls="-", alpha=0.45, zorder=1)))
    fig, axes = _subplots(2, 3, figsize=(16, 7.5), sharey="row")
    for row, vv in ((0, v), (1, vz)):
        for label, p, w, lug, wsl, style in curves:
            tau = _static_curve(vv, p, w, lug, wsl)
            for i in range(3):
                axes[row, i].plot(vv, tau[:, i], label=label, **style)
        for i in range(3):
            ax = axes[row, i]
            ax.axhline(0.0, color="0.7", lw=0.5)
            ax.axvline(0.0, color="0.7", lw=0.5)
            ax.grid(True, lw=0.3, alpha=0.5)
            ax.set_xlim(vv[0], vv[-1])
            ax.set_xlabel("screw speed [rad/s]")
            if i == 0:
                ax.set_ylabel("friction torque [N m]" + (" (zoom)" if row else ""))
            ax.set_title(f"screw {i + 1}" + (f", zoom to +-{_V_ZOOM:g} rad/s" if row else ""),
                         fontsize=10)
    if not curves:
        axes[0, 0].text(0.5, 0.5, "no model", ha="center", va="center",
                        transform=axes[0, 0].transAxes)
    fig.suptitle("Static screw friction at the motor (slider friction folded in)",
                 fontsize=10, y=0.995)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="upper center", ncol=len(handles), fontsize=8,
                   frameon=False, bbox_to_anchor=(0.5, 0.965))
    _margins(fig, 0.8, 0.3, 1.0, 0.6, wspace=0.115, hspace=0.3)
    return _write_figure(fig, path)
