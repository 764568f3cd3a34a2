"""The comparison's results as rows, headline verdicts and printed tables.

Pure functions of a :class:`ctrl.compare.comparison.ComparisonResult`; writing files and
figures is the caller's concern.
"""

from __future__ import annotations

import math

import numpy as np

from ctrl.compare.comparison import ComparisonResult
from ctrl.compare.variants import IDENTIFIED, PLATFORM, TARGETS

__all__ = ["AXES", "comparison_table", "headline", "format_comparison"]

AXES = ("FE", "AA", "IER")
"""The attitude axes of the rows: flexion-extension, abduction-adduction, internal-external."""


def _num(x):
    x = float(x)
    return None if math.isnan(x) else x


def comparison_table(result: ComparisonResult) -> list[dict]:
    """One row per variant, platform (m1, m2) and axis (FE, AA, IER); degrees, N m, s.

    Columns: variant, platform, axis, rms_deg, max_deg, reversal_deg (mean |error| at the
    axis's reversals; None if it has none), n_reversals, rms_norm_deg (the platform's RMS
    error norm), then per screw i = 1..3 tau_rms_Nm_i, tau_max_Nm_i, saturation_s_i.
    """
    rows = []
    for v in result.variants:
        m = result.metrics[v]
        screw = {}
        for i in range(3):
            screw[f"tau_rms_Nm_{i + 1}"] = float(m.tau_rms[i])
            screw[f"tau_max_Nm_{i + 1}"] = float(m.tau_max[i])
            screw[f"saturation_s_{i + 1}"] = float(m.saturation_s[i])
        for j in range(2):
            for i, ax in enumerate(AXES):
                rows.append({"variant": v, "platform": f"m{j + 1}", "axis": ax,
                             "rms_deg": float(m.rms_deg[j, i]), "max_deg": float(m.max_deg[j, i]),
                             "reversal_deg": _num(m.reversal_deg[j, i]),
                             "n_reversals": int(m.n_reversals[i]),
                             "rms_norm_deg": float(m.rms_norm_deg[j]), **screw})
    return rows


def headline(result: ComparisonResult) -> dict:
    """The ratios of RMS attitude error (norm over FE, AA, IER, platform m2).

    Returns:
        {"rms_deg": {variant: value}, "ratios": {name: value}, "targets": :data:`TARGETS`,
        "met": {name: bool}, "oracle_gap_closed": (plain - b) / (plain - c),
        "sentences": [plain-text verdicts with the numbers]}; a ratio whose variants were
        not run is absent.
    """
    rms = {v: float(result.metrics[v].rms_norm_deg[PLATFORM]) for v in result.variants}
    pairs = {"plain_over_identified": ("plain-pd", IDENTIFIED),
             "rigid_over_identified": ("augmented-rigid", IDENTIFIED),
             "identified_over_oracle": (IDENTIFIED, "augmented-oracle")}
    ratios, met, say = {}, {}, []
    for name, (a, b) in pairs.items():
        if a not in rms or b not in rms:
            continue
        r = ratios[name] = rms[a] / rms[b]
        goal = TARGETS[name]
        if name == "identified_over_oracle":
            ok = met[name] = r <= goal
            verdict = "goal met" if ok else f"short of the goal ({r / goal:.3g} times over it)"
            say.append(f"{a}'s RMS attitude error is {r:.3f} times {b}'s ({rms[a]:.3g} deg "
                       f"against {rms[b]:.3g} deg; goal: at most {goal:g} times): {verdict}")
        else:
            ok = met[name] = r >= goal
            verdict = "goal met" if ok else f"short of the goal ({goal / r:.3g} times too little)"
            say.append(f"{b} tracks {r:.3g} times better than {a} (RMS attitude error "
                       f"{rms[b]:.3g} deg against {rms[a]:.3g} deg; goal: at least {goal:g} "
                       f"times): {verdict}")
    out = {"rms_deg": rms, "ratios": ratios, "targets": dict(TARGETS), "met": met}
    if {"plain-pd", IDENTIFIED, "augmented-oracle"} <= set(rms):
        gap = rms["plain-pd"] - rms["augmented-oracle"]
        out["oracle_gap_closed"] = (rms["plain-pd"] - rms[IDENTIFIED]) / gap
    if met.get("identified_over_oracle") is False:
        mm = result.mismatch
        oracle, kp = rms["augmented-oracle"], np.mean(result.config["design"]["kp_Nm_per_rad"])
        say.append(
            f"why: {IDENTIFIED} exceeds augmented-oracle by {rms[IDENTIFIED] - oracle:.3g} deg "
            f"RMS. The "
            f"identified model's torque differs from the true parameters' by RMS "
            f"{_mnm(mm['tau_rms'])} mN m (max {_mnm(mm['tau_max'])}) along the reference; "
            f"through the PD (K_p {kp:.3g} N m/rad) that alone predicts "
            f"{mm['predicted_rms_deg']:.3g} deg RMS (quasi-static estimate; the loop "
            f"attenuates mismatch pulses shorter than its response). The oracle's own "
            f"{oracle:.3g} deg is the floor of the sampled loop (a torque held over each period "
            f"after a one-sample delay cannot follow friction that changes within a period: "
            f"the Coulomb flip at screw reversals, the eq. 16 moment turning with omega), so "
            f"the goal leaves at most {0.2 * oracle:.2g} deg to model error, "
            f"{mm['predicted_rms_deg'] / (0.2 * oracle):.3g} times less than the mismatch above "
            f"gives: out of reach for a fitted model without the plant's friction terms. "
            f"{IDENTIFIED} closes {100 * out['oracle_gap_closed']:.2f} % of the gap from "
            "plain-pd to augmented-oracle.")
    u = result.uncertainty
    if u is not None and u.summary:
        s = u.summary
        say.append(f"uncertainty: {IDENTIFIED} over {int((~u.failed).sum())} parameter draws "
                   f"from the identification's covariance: RMS attitude error "
                   f"{s['mean']:.3g} +- {s['std']:.2g} deg, 95 % range [{s['p2.5']:.3g}, "
                   f"{s['p97.5']:.3g}] deg" + (f"; {int(u.failed.sum())} draws went "
                                               "non-finite" if u.failed.any() else ""))
    out["sentences"] = say
    return out


def _mnm(x):
    return "[" + ", ".join(f"{1e3 * v:.3g}" for v in np.asarray(x)) + "]"


def _fmt(x, w=9):
    return f"{'n/a':>{w}}" if x is None or (isinstance(x, float) and math.isnan(x)) else \
        f"{x:>{w}.3g}"


def format_comparison(result: ComparisonResult) -> str:
    """The printed tables (platform m2, degrees and N m) and the headline.

    Args:
        result: a :class:`~ctrl.compare.comparison.ComparisonResult`.

    Returns:
        Plain text, several lines: the tracking-error table, the torque table, the headline.
    """
    w = max(len(v) for v in result.variants)
    j = PLATFORM
    same = all(np.array_equal(result.metrics[v].rms_deg[0], result.metrics[v].rms_deg[1])
               for v in result.variants)
    lines = [f"tracking error [deg], platform m{j + 1}"
             + (" (m1 identical: both platforms share one rotation)" if same else "")
             + f", window {result.t_start:g}-{result.t_end:g} s",
             f"{'variant':<{w}} {'rms FE':>9} {'rms AA':>9} {'rms IER':>9} {'rms |e|':>9}"
             f" {'max FE':>9} {'max AA':>9} {'max IER':>9} {'rev FE':>9} {'rev AA':>9}"
             f" {'rev IER':>9}"]
    for v in result.variants:
        m = result.metrics[v]
        vals = [*m.rms_deg[j], m.rms_norm_deg[j], *m.max_deg[j], *m.reversal_deg[j]]
        lines.append(f"{v:<{w}} " + " ".join(_fmt(float(x)) for x in vals))
    lines += ["", "motor torque per screw [N m], time at the limit [s]",
              f"{'variant':<{w}} {'rms 1':>9} {'rms 2':>9} {'rms 3':>9} {'max 1':>9}"
              f" {'max 2':>9} {'max 3':>9} {'sat 1':>9} {'sat 2':>9} {'sat 3':>9}"]
    for v in result.variants:
        m = result.metrics[v]
        vals = [*m.tau_rms, *m.tau_max, *m.saturation_s]
        lines.append(f"{v:<{w}} " + " ".join(_fmt(float(x)) for x in vals))
    lines += ["", "headline (RMS attitude error norm):"]
    lines += [f"  {s}" for s in headline(result)["sentences"]]
    return "\n".join(lines)
