"""The output folder of a resumable study: its config, ``--resume`` and ``--force``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

__all__ = ["open_study_dir"]


def open_study_dir(out: Path, cfg: dict, resume: bool, force: bool, name: str,
                   subdir: str, defaults: dict | None = None) -> None:
    """Make ``out`` ready for a study run with options ``cfg`` (``cfg["schema"]`` its schema).

    ``resume`` keeps an existing ``out`` whose ``config.json`` holds the same options (a key
    missing there reads as ``defaults[key]``: an option added after that run was made);
    otherwise an existing ``out`` is replaced only with ``force`` and only if it is a run of
    this study, and a fresh ``out/subdir`` and ``out/config.json`` are written.

    Raises:
        SystemExit: ``resume`` with other options than the run there.
        FileExistsError: ``out`` exists without ``force``, or is not a run of this study.
    """
    from experiments.cli.rundir import check_run_dir
    from ident.core.atomic import atomic_write_text

    out = Path(out)
    if resume and out.exists():
        old = json.loads((out / "config.json").read_text(encoding="utf-8"))
        defaults = defaults or {}
        if {k: old.get(k, defaults.get(k)) for k in cfg} != cfg:
            raise SystemExit(f"{out}: --resume with other options than the run there ({old})")
        return
    if out.exists():
        check_run_dir(out, force, "config.json", cfg["schema"], name)
        shutil.rmtree(out)
    (out / subdir).mkdir(parents=True)
    atomic_write_text(out / "config.json", json.dumps(cfg, indent=1) + "\n")
