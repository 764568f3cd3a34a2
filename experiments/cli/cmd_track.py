"""``hipsim track``: the friction through a long test, block log by block log.

    hipsim track LOG_OR_FOLDER... --out DIR [--params PARAMS.json] [--force]
                 [--walk-rel X] [--walk-rel-cf X] [--alarm-chi2 X] [--track-c0]
                 [--torque-gain auto|none|G1,G2,G3|FILE.json] [--no-plots] [--no-progress]

Reads the block logs in order (a folder contributes its logs sorted by name), checks that
each continues the previous one, and tracks the screw Coulomb and viscous torques and the
hip specimen's friction (c_F, mu_h) with a random-walk Kalman filter, the inertias held at
the offline fit ``--params`` (a ``hipsim identify`` params.json; default: the first log's
sidecar ``true_params``, which only a synthetic log has). The torques are divided by the
torque measurement's gain per motor (``--torque-gain``; by default the collection PD's replay
of the first block, when its sidecar records the PD: the absolute torque scale is what torque
data cannot see, and a 1 % gain error is a 1 % bias of every tracked value). Writes
``DIR/cycles.csv``, ``DIR/cycles.parquet``, ``DIR/plots/*.png``, ``DIR/track.json``
(settings, assumptions, the torque gains' source) and ``DIR/state.json``; running the same
command again resumes where it stopped (new blocks may be added at the end); ``--force``
starts over. See docs/tracking.md and
:func:`ident.track.stream.track_logs`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "track"
HELP = "track the friction and the specimen's mu_h per cycle through a sequence of block logs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG_OR_FOLDER",
                   help="block logs (.csv/.parquet with sidecar) or folders of them, in order")
    p.add_argument("--out", required=True, type=Path, help="output folder (resumed if there)")
    p.add_argument("--params", type=Path, default=None,
                   help="offline fit (hipsim.params/1 JSON or identification export); default "
                        "the first log's sidecar true_params (synthetic logs)")
    p.add_argument("--force", action="store_true", help="discard an earlier run in --out")
    p.add_argument("--walk-rel", type=float, default=1e-3,
                   help="relative random-walk std per cycle of the screw terms "
                        "(default %(default)s)")
    p.add_argument("--walk-rel-cf", type=float, default=1e-4,
                   help="relative random-walk std per cycle of c_F, the specimen (its steps "
                        "are caught by the change alarm; default %(default)s)")
    p.add_argument("--alarm-chi2", type=float, default=150.0,
                   help="chi-square threshold of the change alarm per 0.1 s window "
                        "(default %(default)s)")
    p.add_argument("--track-c0", action="store_true",
                   help="track c_0 too instead of holding the thrust bearing at the fit")
    p.add_argument("--torque-gain", default="auto", metavar="auto|none|G1,G2,G3|FILE.json",
                   help="the torque measurement's gain per motor, which the logged torques "
                        "are divided by: 'auto' (default) replays the collection PD recorded "
                        "in the first block's sidecar (extra.collector) against its torques, "
                        "or uses 1 when none is recorded; 'none' uses 1; three numbers; or a "
                        "JSON file with a 'torque_gain' list (hipsim identify's "
                        "reversal.json)")
    p.add_argument("--no-plots", action="store_true", help="do not write plots/*.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _params(args, files):
    import json

    from ident.model.params_io import params_from_json_dict

    if args.params is not None:
        from ctrl.compare.draws import load_identified

        return load_identified(args.params)[0], str(args.params)
    side = Path(files[0]).with_suffix(".json")
    try:
        tp = json.loads(side.read_text(encoding="utf-8")).get("true_params")
    except (OSError, ValueError) as err:
        raise ValueError(f"{side}: cannot read the sidecar for its true_params ({err}); "
                         "pass --params") from None
    if not tp:
        raise ValueError(f"{side}: has no true_params (a rig log); pass --params with the "
                         "offline fit (hipsim identify ... params.json)")
    return params_from_json_dict(tp), f"{side} true_params"


def _torque_gain(spec: str, first: Path, log, params):
    """(gains (3,) or None, how) from ``--torque-gain`` (``log``: the first block, read from
    ``first``); ValueError naming the option."""
    import json

    import numpy as np

    from ident.track.data import check_torque_gain

    if spec == "none":
        return None, "none (torques as logged)"
    if spec == "auto":
        if not isinstance((log.meta.get("extra") or {}).get("collector"), dict):
            return None, (f"1 ({first}'s sidecar records no collection PD to replay; pass "
                          "--torque-gain for a calibrated rig)")
        from ctrl.sysid.output_error import replayed_torque_gain

        g = replayed_torque_gain(log, params, str(first))
        return g, f"{np.round(g, 5).tolist()} from the collection PD's replay of {first}"
    path = Path(spec)
    if path.suffix == ".json" or path.exists():
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise ValueError(f"--torque-gain {spec}: cannot read it as JSON ({err})") from None
        if not isinstance(doc, dict) or "torque_gain" not in doc:
            raise ValueError(f"--torque-gain {spec}: expected a JSON object with a "
                             "'torque_gain' list of 3 numbers (hipsim identify's reversal.json)")
        g = check_torque_gain(doc["torque_gain"], f"{path}: torque_gain")
        return g, f"{np.round(g, 5).tolist()} from {path}"
    try:
        vals = [float(v) for v in spec.split(",")]
    except ValueError:
        vals = None
    if vals is None or len(vals) != 3:
        raise ValueError(f"--torque-gain: expected auto, none, three comma-separated numbers "
                         f"or a JSON file, got {spec!r}")
    g = check_torque_gain(vals, "--torque-gain")
    return g, f"{g.tolist()} (given)"


def run(args) -> int:
    import math

    from ident.track.stream import expand_inputs, track_logs
    from ident.track.tracker import TrackerConfig

    for name in ("walk_rel", "walk_rel_cf"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"--{name.replace('_', '-')}: expected a number >= 0, got {v}")
    if not (math.isfinite(args.alarm_chi2) and args.alarm_chi2 > 0):
        raise ValueError(f"--alarm-chi2: expected a positive number, got {args.alarm_chi2}")
    files = expand_inputs(args.logs)
    params, source = _params(args, files)
    from ident.logs.runlog import read_log

    log0 = read_log(files[0])
    period = log0.meta["profile"]["period_s"]
    if not period:
        raise ValueError(f"{files[0]}: the profile has no period; tracking needs cycles")
    gain, gain_how = _torque_gain(args.torque_gain, files[0], log0, params)
    rate = log0.sample_rate
    walk = (args.walk_rel_cf,) + (args.walk_rel,) * 7  # c_F, c_0 (held), screw terms
    config = TrackerConfig(walk_rel=walk, alarm_chi2=args.alarm_chi2,
                           hold_c0=not args.track_c0,
                           samples_per_cycle=int(round(period * rate)), sample_rate_hz=rate)
    bar = None
    if not args.no_progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(files), unit="block", desc="track", file=sys.stderr)

    def progress(done, total, name):
        if bar is not None:
            bar.update(done - bar.n)
            bar.set_postfix_str(name)

    def warn(msg):
        print(f"hipsim track: warning: {msg}", file=sys.stderr)

    try:
        s = track_logs(files, args.out, params, config=config, force=args.force,
                       progress=progress, warn=warn, plots=not args.no_plots,
                       torque_gain=gain, torque_gain_source=gain_how)
    finally:
        if bar is not None:
            bar.close()
    print(f"hipsim track: {s['blocks_done']} block(s) {'resumed' if s['resumed'] else 'done'}"
          f", {len(s['blocks_skipped'])} skipped, {s['rows']} cycle rows in "
          f"{Path(args.out) / 'cycles.csv'}"
          + (" (the last, cycle still open, provisional)" if s["open_rows"] else "")
          + f"; offline fit: {source}; torque gains: {gain_how}")
    return 0
