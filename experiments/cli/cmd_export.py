"""``hipsim export``: convert an identification run into JSON, YAML or a feedforward table.

    hipsim export RUN_DIR --format json|yaml|feedforward-csv [--profile iso14242-walking]
                  [--points 1000] [--out FILE] [--force]

Reads ``RUN_DIR/params.json`` (validated by :func:`ident.fit.export.load_fit`; RUN_DIR may also
be the params file itself). ``json``/``yaml``: the fit export (schema ``hipsim.fit/1``) in that
format; ``feedforward-csv``: predicted motor torques over one cycle of ``--profile`` at
``--points`` phases (:func:`ident.fit.export.feedforward_table`). Default ``--out``:
``RUN_DIR/export.<json|yaml>`` (beside ``params.json``, which it never replaces) or
``RUN_DIR/feedforward_<profile>.csv``; an existing file is refused without ``--force``.
``--out -`` writes the document to stdout instead (and the "wrote" line to stderr).
"""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "export"
HELP = "export an identification run as JSON, YAML or a feedforward torque table (CSV)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", type=Path, help="run directory of hipsim identify (or its "
                                              "params.json)")
    p.add_argument("--format", required=True, choices=("json", "yaml", "feedforward-csv"))
    p.add_argument("--profile", default="iso14242-walking",
                   help="profile of the feedforward table (default %(default)s)")
    p.add_argument("--points", type=int, default=1000,
                   help="phase samples of the feedforward table (default %(default)s)")
    p.add_argument("--out", type=Path, default=None,
                   help="output file, or '-' for stdout (default RUN_DIR/export.json, "
                        "RUN_DIR/export.yaml, RUN_DIR/feedforward_PROFILE.csv)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")


def stdout_is_data(args) -> bool:
    """``--out -``: the export itself goes to stdout (``hipsim -q`` leaves it there)."""
    return args.out is not None and str(args.out) == "-"


def run(args) -> int:
    import sys

    import ident
    from ident.core.errors import check_output_location
    from ident.fit.export import feedforward_table, load_fit

    src = Path(args.run_dir)
    params_file = src / "params.json" if src.is_dir() else src
    if not params_file.exists():
        raise FileNotFoundError(f"{params_file}: no such file (run 'hipsim identify' first; a "
                                "NONPHYSICAL fit writes no params.json)")
    base = params_file.parent
    params, record = load_fit(params_file)
    to_stdout = stdout_is_data(args)
    if args.format == "feedforward-csv":
        if args.points < 2:
            raise ValueError(f"--points: expected an integer >= 2, got {args.points}")
        prof = ident.builtin_profile(args.profile)
        if to_stdout:
            import tempfile

            with tempfile.TemporaryDirectory() as d:
                tmp = Path(d) / "feedforward.csv"
                feedforward_table(params, prof, args.points, tmp)
                sys.stdout.write(tmp.read_text(encoding="utf-8"))
            out = "stdout"
        else:
            out = args.out or base / f"feedforward_{args.profile}.csv"
            check_output_location(out, "--out", is_dir=False)  # before the computation
            feedforward_table(params, prof, args.points, out, overwrite=args.force)
    else:
        text_dict = _document(params_file)
        if to_stdout:
            sys.stdout.write(_text(text_dict, args.format))
            out = "stdout"
        else:
            out = args.out or base / f"export.{args.format}"
            check_output_location(out, "--out", is_dir=False)
            if Path(out).resolve() == params_file.resolve():
                raise ValueError(f"--out {out}: would overwrite the source {params_file}")
            _write(text_dict, out, args.format, args.force)
    sys.stdout.flush()
    print(f"wrote {out} (from {params_file}, method {record.method})",
          file=sys.stderr if to_stdout else sys.stdout)
    return 0


def _document(path: Path) -> dict:
    import json

    return json.loads(path.read_text(encoding="utf-8"))


def _text(doc: dict, fmt: str) -> str:
    """The export document as JSON or YAML text."""
    import json

    import yaml

    if fmt == "json":
        return json.dumps(doc, indent=2, allow_nan=False) + "\n"
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)


def _write(doc: dict, out, fmt: str, force: bool) -> None:
    """Write the (already validated) export document in ``fmt``, atomically."""
    from ident.core.atomic import atomic_write_text

    text = _text(doc, fmt)
    out = Path(out)
    if out.exists() and not force:
        raise FileExistsError(f"{out}: exists; pass --force to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text, overwrite=force)
