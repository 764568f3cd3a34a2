"""``hipsim import-tdms``: convert a LabVIEW TDMS recording into a run log.

    hipsim import-tdms FILE.tdms --map MAPPING.json|.toml --out DIR [--format csv|parquet]
                       [--force]

Reads FILE with the channel mapping (:func:`ident.logs.tdms.import_tdms`, docs/log-format.md,
"TDMS import"), validates the result like any log and writes ``DIR/log.<format>``,
``DIR/log.json`` (the sidecar) and ``DIR/import.json`` (schema ``hipsim.import-tdms/1``: the
TDMS file, its sha256 and the mapping), built beside DIR and renamed into place; an existing
DIR is replaced only with ``--force`` and only if it is an earlier import. ``hipsim identify
DIR`` then reads the log.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from experiments.cli.rundir import build_run_dir, check_run_dir

NAME = "import-tdms"
HELP = "convert a LabVIEW TDMS recording into a run log (table + sidecar) through a mapping"
SCHEMA = "hipsim.import-tdms/1"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("tdms", type=Path, help="the .tdms file")
    p.add_argument("--map", required=True, type=Path, dest="mapping",
                   help="channel mapping, JSON or TOML (docs/log-format.md, 'Mapping file')")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv",
                   help="table format (default %(default)s)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing output directory of an earlier import")


def _check_target(out: Path, force: bool) -> None:
    check_run_dir(out, force, "import.json", SCHEMA, "hipsim import-tdms")


def run(args) -> int:
    from ident.core.errors import check_output_location
    from ident.logs.runlog import write_log
    from ident.logs.tdms import import_tdms

    out = Path(args.out)
    if not Path(args.tdms).exists():
        raise FileNotFoundError(f"{args.tdms}: no such TDMS file")
    _check_target(out, args.force)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{parent}: the parent folder of --out does not exist")
    check_output_location(out, "--out", is_dir=True)
    log = import_tdms(args.tdms, args.mapping)
    info = log.meta["extra"]["tdms"]
    marker = {"schema": SCHEMA, "tdms_file": str(args.tdms), "tdms_sha256": info["sha256"],
              "mapping_file": str(args.mapping), "format": args.format,
              "n_samples": log.n_samples, "sample_rate_hz": log.sample_rate}

    def fill(tmp: Path) -> None:
        write_log(log, tmp / f"log.{args.format}", format=args.format)
        with open(tmp / "import.json", "w", encoding="utf-8", newline="") as f:
            f.write(json.dumps(marker, indent=2, sort_keys=True, allow_nan=False) + "\n")

    build_run_dir(out, fill, lambda: _check_target(out, args.force))
    per = log.meta["profile"]["period_s"]
    cyc = f", {log.cycles()} whole cycle(s) of {per:g} s" if per else ""
    print(f"wrote {out}/log.{args.format} ({log.n_samples} samples at {log.sample_rate:g} Hz"
          f"{cyc}; torque_timing {log.meta['torque_timing']!r}, load_timing "
          f"{log.meta['load_timing']!r}) and import.json")
    return 0
