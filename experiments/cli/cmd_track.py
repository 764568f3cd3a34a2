"""``hipsim track``: the friction through a long test, block log by block log.

    hipsim track LOG_OR_FOLDER... --out DIR [--params PARAMS.json] [--force]
                 [--walk-rel X] [--walk-rel-cf X] [--alarm-chi2 X] [--track-c0]
                 [--no-plots] [--no-progress]

Reads the block logs in order (a folder contributes its logs sorted by name), checks that
each continues the previous one, and tracks the screw Coulomb and viscous torques and the
hip specimen's friction (c_F, mu_h) with a random-walk Kalman filter, the inertias held at
the offline fit ``--params`` (a ``hipsim identify`` params.json; default: the first log's
sidecar ``true_params``, which only a synthetic log has). Writes ``DIR/cycles.csv``,
``DIR/cycles.parquet``, ``DIR/plots/*.png``, ``DIR/track.json`` (settings and assumptions)
and ``DIR/state.json``; running the same command again resumes where it stopped (new
blocks may be added at the end); ``--force`` starts over. See docs/tracking.md and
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
                       progress=progress, warn=warn, plots=not args.no_plots)
    finally:
        if bar is not None:
            bar.close()
    print(f"hipsim track: {s['blocks_done']} block(s) {'resumed' if s['resumed'] else 'done'}"
          f", {len(s['blocks_skipped'])} skipped, {s['rows']} cycle rows in "
          f"{Path(args.out) / 'cycles.csv'} (offline fit: {source})")
    return 0
