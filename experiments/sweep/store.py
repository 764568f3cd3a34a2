"""The sweep's output folder: a manifest, one Parquet part per finished point, the table.

Layout of ``OUT``::

    sweep.json        schema, spec hash, the normalised spec, points, software version
    spec.toml         the spec as given
    parts/            one file per finished point, p<index>-<key>.parquet (one row each)
    results.parquet   every part, one row per point, sorted by point (rebuilt at the end)
    summary.md, plots/   the report (experiments.sweep.report)

A part is written to a temporary name and hard-linked into place (:mod:`ident.core.atomic`),
so a killed sweep leaves only whole parts and a point is never written twice; resuming skips
the points whose part exists. A lock file keeps two sweeps out of one folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from experiments.sweep.spec import SCHEMA, Point, SweepSpec
from ident.core.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["ResultStore", "read_results"]

MANIFEST = "sweep.json"
_OWNED = ("parts", "results.parquet", "summary.md", "plots", "spec.toml", MANIFEST)


def _part_name(index: int, key: str) -> str:
    return f"p{index:07d}-{key}.parquet"


def _table_bytes(table: pa.Table) -> bytes:
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


class ResultStore:
    """The output folder of one spec (see the module docstring)."""

    def __init__(self, out, spec: SweepSpec):
        self.out = Path(out)
        self.spec = spec
        self.parts = self.out / "parts"
        self._lock = None

    # -- checks before any task -------------------------------------------------------
    def check(self, force: bool) -> str:
        """Refuse a folder holding another spec's results unless ``force``.

        Returns:
            "new" (nothing there), "resume" (this spec's results) or "replace" (another
            spec's results, ``force`` given: they are removed by :meth:`open`).

        Raises:
            FileExistsError: a file, a non-sweep folder that is not empty, or another spec's
                results without ``force``.
        """
        out = self.out
        if not out.exists():
            return "new"
        if not out.is_dir():
            raise FileExistsError(f"{out} exists and is not a directory")
        if not any(out.iterdir()):
            return "new"
        try:
            man = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
            ok = man.get("schema") == SCHEMA
        except (OSError, ValueError, AttributeError):
            ok = False
        if not ok:
            raise FileExistsError(f"{out} exists and is not a sweep folder (no {MANIFEST} with "
                                  f"schema {SCHEMA!r}); refusing to write into it even with "
                                  "--force")
        if man.get("spec_hash") == self.spec.hash:
            return "resume"
        if not force:
            raise FileExistsError(
                f"{out} holds the results of another spec ({man.get('name')!r}, "
                f"{man.get('spec_hash')}; this one is {self.spec.hash}); pass --force to "
                "discard them, or choose another --out")
        return "replace"

    def open(self, mode: str, spec_text: str, n_points: int) -> None:
        """Take the folder's lock, clear another spec's results (mode "replace"), write the
        manifest.

        Raises:
            FileExistsError: another sweep holds the lock.
        """
        from ident.core.version import software_version

        self.out.mkdir(parents=True, exist_ok=True)
        fh = open(self.out / ".lock", "a+")  # noqa: SIM115 (held until close)
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise FileExistsError(f"{self.out}: another sweep is writing into this folder "
                                  "(its lock is held)") from None
        self._lock = fh
        if mode == "replace":
            for name in _OWNED:
                p = self.out / name
                if p.is_dir():
                    shutil.rmtree(p)
                elif p.exists():
                    p.unlink()
        self.parts.mkdir(exist_ok=True)
        for stale in self.parts.glob(".*.tmp"):  # a killed writer's temporary file
            with contextlib.suppress(OSError):
                stale.unlink()
        man = {"schema": SCHEMA, "name": self.spec.name, "spec_hash": self.spec.hash,
               "n_points": n_points, "software_version": software_version(),
               "spec": self.spec.to_dict()}
        atomic_write_text(self.out / MANIFEST, json.dumps(man, indent=2) + "\n",
                          overwrite=True)
        atomic_write_text(self.out / "spec.toml", spec_text, overwrite=True)

    def close(self) -> None:
        if self._lock is not None:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    # -- rows -------------------------------------------------------------------------
    def done(self) -> set[str]:
        """Keys of the finished points (from the part file names)."""
        return {f.stem.split("-", 1)[1] for f in self.parts.glob("p*.parquet")}

    def failed_keys(self) -> set[str]:
        """Keys of the finished points whose status is "error"."""
        bad = set()
        for f in self.parts.glob("p*.parquet"):
            t = pq.read_table(f, columns=["status"])
            if t.column("status")[0].as_py() != "ok":
                bad.add(f.stem.split("-", 1)[1])
        return bad

    def forget(self, keys: set[str]) -> None:
        """Remove the parts of these points (``--retry-failed``)."""
        for f in self.parts.glob("p*.parquet"):
            if f.stem.split("-", 1)[1] in keys:
                f.unlink()

    def write_row(self, point: Point, row: dict) -> bool:
        """Write one finished point's part; False if it was already there (nothing written).

        Raises:
            ValueError: the row is not this point's.
        """
        if row.get("point_key") != point.key or row.get("point") != point.index:
            raise ValueError(f"row of point {row.get('point')} ({row.get('point_key')}) "
                             f"given for point {point.index} ({point.key})")
        path = self.parts / _part_name(point.index, point.key)
        try:
            atomic_write_bytes(path, _table_bytes(pa.Table.from_pylist([row])))
        except FileExistsError:
            return False
        return True

    def consolidate(self) -> pa.Table:
        """Concatenate every part into ``results.parquet`` (sorted by point) and return it."""
        tables = [pq.read_table(f) for f in sorted(self.parts.glob("p*.parquet"))]
        if not tables:
            table = pa.table({"point": pa.array([], pa.int64())})
        else:
            table = pa.concat_tables(tables, promote_options="permissive")
            table = table.sort_by("point")
        atomic_write_bytes(self.out / "results.parquet", _table_bytes(table), overwrite=True)
        return table


def read_results(out) -> pa.Table:
    """The result table of a sweep folder (``results.parquet``, or its parts if the sweep
    was interrupted before consolidating).

    Raises:
        FileNotFoundError: not a sweep folder.
    """
    out = Path(out)
    if not (out / MANIFEST).is_file():
        raise FileNotFoundError(f"{out}: not a sweep folder (no {MANIFEST})")
    parts = sorted((out / "parts").glob("p*.parquet"))
    res = out / "results.parquet"
    if res.is_file() and (not parts or os.path.getmtime(res) >= max(
            os.path.getmtime(p) for p in parts)):
        return pq.read_table(res)
    if not parts:
        return pa.table({"point": pa.array([], pa.int64())})
    return pa.concat_tables([pq.read_table(p) for p in parts],
                            promote_options="permissive").sort_by("point")
