"""A campaign's results: a directory of Parquet files, one row per run, never lost.

    NAME.parquet/                 what `--out` names (pandas, polars, DuckDB and pyarrow read it
      _campaign.json              as one table: `pandas.read_parquet("NAME.parquet")`)
      part-000001.parquet         the rows of the runs that finished together, written atomically
      part-000002.parquet         (a temporary file renamed) as they arrive
      _worst/                     the worst cases, as stand-alone mission files

`_campaign.json` holds the campaign's identity (what decides its cases), its file's content, its base
missions and its columns; a directory of another identity is refused. A kill loses at most the runs
in flight: every part on disk is whole, and a run again skips the cases it holds. At the end of a
complete run the parts are compacted into one (the old ones removed after the new one is whole;
rows are keyed by case id, the last part wins, so a kill in between loses nothing either).

A row: case_id, index, mission, variant and variant_of (a twin: the variant it was flown as and its
case's id; null for a case's own run), every varied input by its key path (a twin's are its
case's), status (ok, invalid, error, timeout, crashed), error, wall_time_s, cpu_time_s, worker,
sim_time_s, finished, then legN.<metric> for every heading leg and wpN.<metric> for every waypoint
of the report, N the number of its item (leg3. is the heading leg that is item 3; a settling time
that never came is +inf), and the heading trace (trace_t0_s, trace_dt_s, trace_heading_deg,
trace_setpoint_deg).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any, Iterable

from bridge.files.atomic import atomic_write
from bridge.files.campaign import Campaign
from bridge.harness.metrics import LEG_KEYS, WAYPOINT_KEYS

FORMAT = 2  # 2: legN. and wpN. name the item's number (1: the Nth leg or waypoint), settling_time_0p5pct_s
META = "_campaign.json"
LOCK = "_campaign.lock"
WORST_DIR = "_worst"
_PART = re.compile(r"^part-(\d{6,})\.parquet$")


class ResultsError(Exception):
    """A results directory that cannot be used, as one line."""


def columns(campaign: Campaign) -> list[tuple[str, str]]:
    """(name, type) of every column, in order; types: str, int, float, bool, float32_list."""
    cols = [("case_id", "str"), ("index", "int"), ("mission", "str"), ("variant", "str"), ("variant_of", "str")]
    cols += [(a.path, a.column_type) for a in campaign.axes]
    cols += [("status", "str"), ("error", "str"), ("wall_time_s", "float"), ("cpu_time_s", "float"), ("worker", "str"),
             ("sim_time_s", "float"), ("finished", "bool")]
    for n in campaign.legs:
        cols += [(f"leg{n}.{k}", "float") for k in LEG_KEYS]
    for n in campaign.waypoints:
        cols += [(f"wp{n}.{k}", "bool" if k == "reached" else "float") for k in WAYPOINT_KEYS]
    cols += [("trace_t0_s", "float"), ("trace_dt_s", "float"), ("trace_heading_deg", "float32_list"),
             ("trace_setpoint_deg", "float32_list")]
    return cols


def _arrow_schema(cols: list[tuple[str, str]]):
    import pyarrow as pa

    types = {"str": pa.string(), "int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(),
             "float32_list": pa.list_(pa.float32())}
    return pa.schema([(name, types[t]) for name, t in cols])


def row_of(case, result: dict, campaign: Campaign) -> dict:
    """The row of a finished case (its result from worker.run_case)."""
    row: dict[str, Any] = {"case_id": case.case_id, "index": case.index, "mission": case.mission,
                           "variant": case.variant, "variant_of": case.variant_of, **case.inputs}
    for k in ("status", "error", "wall_time_s", "cpu_time_s", "worker", "sim_time_s", "finished"):
        row[k] = result.get(k)
    for leg in result.get("legs") or []:
        for k in LEG_KEYS:
            row[f"leg{leg['item']}.{k}"] = leg.get(k)
    for wp in result.get("waypoints") or []:
        for k in WAYPOINT_KEYS:
            row[f"wp{wp['item']}.{k}"] = wp.get(k)
    tr = result.get("trace")
    if tr is not None:
        row.update(trace_t0_s=tr["t0_s"], trace_dt_s=tr["dt_s"], trace_heading_deg=tr["heading_deg"],
                   trace_setpoint_deg=tr["setpoint_deg"])
    return row


def meta_of(campaign: Campaign) -> dict:
    from bridge.tools.campaign.worker import code_fingerprint

    return {
        "format": FORMAT, "identity": campaign.identity, "name": campaign.name, "source": campaign.source,
        "description": campaign.description, "spec": campaign.spec, "samples": campaign.samples,
        "size": campaign.size, "runs": campaign.run_count, "require": [c.text for c in campaign.criteria],
        "worst": campaign.worst, "variants": {v.name: v.overrides for v in campaign.variants},
        "bases": [{"name": b.name, "source": b.source, "digest": b.digest, "legs": list(b.legs),
                   "waypoints": list(b.waypoints), "mapping": b.mapping} for b in campaign.bases],
        "inputs": [a.path for a in campaign.axes], "legs": list(campaign.legs), "waypoints": list(campaign.waypoints),
        "columns": columns(campaign), "code": code_fingerprint(),
    }


class ResultStore:
    """One results directory. `open` checks it belongs to the campaign (or creates it) and locks it
    for this process; `read` gives its rows; `append` writes a part; `compact` merges them."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.meta: dict | None = None
        self._lock_held = None  # bridge.files.lock.FileLock, while this process writes here

    # ---- opening ----
    @classmethod
    def for_campaign(cls, path: str | Path, campaign: Campaign) -> "ResultStore":
        store = cls(path)
        p = store.path
        if p.exists() and not p.is_dir():
            raise ResultsError(f"--out {p}: is a file; expected a results directory (it is created)")
        meta_path = p / META
        if p.is_dir() and meta_path.exists():
            old = store._read_meta()
            if old.get("identity") != campaign.identity:
                raise ResultsError(
                    f"--out {p}: holds the results of another campaign ({old.get('name')!r} from {old.get('source')}, "
                    f"identity {old.get('identity')}); this is {campaign.name!r}, identity {campaign.identity} "
                    "(its missions, set, vary, seed or sampling differ); give another --out, or remove it")
        elif p.is_dir() and any(not n.startswith(".") for n in os.listdir(p)):
            raise ResultsError(f"--out {p}: a directory that is not a campaign's results (no {META}); expected a new "
                               "or an empty directory, or one an earlier run of this campaign wrote")
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ResultsError(f"--out {p}: cannot create it: {e.strerror or e}") from None
        store._lock()
        new = meta_of(campaign)
        try:
            atomic_write(meta_path, json.dumps(new, indent=1, allow_nan=False, default=str) + "\n")
        except OSError as e:
            raise ResultsError(f"--out {p}: cannot write {META}: {e.strerror or e}") from None
        store.meta = new
        return store

    @classmethod
    def existing(cls, path: str | Path) -> "ResultStore":
        store = cls(path)
        if not store.path.is_dir() or not (store.path / META).is_file():
            raise ResultsError(f"{store.path}: not a campaign's results directory (expected {META} in it, "
                               "as `auvemu campaign FILE --out DIR` writes)")
        store.meta = store._read_meta()
        return store

    def _read_meta(self) -> dict:
        try:
            meta = json.loads((self.path / META).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise ResultsError(f"{self.path / META}: cannot read it: {e}") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            older = isinstance(meta, dict) and isinstance(meta.get("format"), int) and meta["format"] < FORMAT
            raise ResultsError(f"{self.path / META}: not a results description of format {FORMAT}"
                               + (f" (it is of format {meta['format']}, from an older auvemu, whose legN. and wpN. "
                                  "counted legs and waypoints; run the campaign again into another --out)"
                                  if older else ""))
        return meta

    def _lock(self) -> None:
        from bridge.files.lock import FileLock, LockError

        lock = FileLock(self.path / LOCK, f"--out {self.path}", holder="another `auvemu campaign`",
                        hint="it writes its results there; wait for it, or give another --out")
        try:
            self._lock_held = lock.acquire()
        except LockError as e:
            raise ResultsError(str(e)) from None

    def close(self) -> None:
        if self._lock_held is not None:
            self._lock_held.release()
            self._lock_held = None

    # ---- rows ----
    def parts(self) -> list[Path]:
        try:
            names = os.listdir(self.path)
        except OSError:
            return []
        return sorted((self.path / n for n in names if _PART.match(n)), key=lambda q: int(_PART.match(q.name).group(1)))

    def read(self) -> dict[str, dict]:
        """Every row, by case id (a later part's row replaces an earlier one's)."""
        import pyarrow.parquet as pq

        rows: dict[str, dict] = {}
        for part in self.parts():
            try:
                table = pq.read_table(part)
            except Exception as e:  # noqa: BLE001 -- pyarrow's errors have no common base
                raise ResultsError(f"{part}: cannot read it: {e}") from None
            for row in table.to_pylist():
                rows[row["case_id"]] = row
        return rows

    def append(self, rows: Iterable[dict]) -> Path | None:
        rows = list(rows)
        if not rows:
            return None
        parts = self.parts()
        n = int(_PART.match(parts[-1].name).group(1)) + 1 if parts else 1
        target = self.path / f"part-{n:06d}.parquet"
        self._write(target, rows)
        return target

    def _write(self, target: Path, rows: list[dict]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols = [tuple(c) for c in self.meta["columns"]]
        schema = _arrow_schema(cols)
        table = pa.Table.from_pylist([{name: r.get(name) for name, _ in cols} for r in rows], schema=schema)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink, compression="zstd")
        try:
            atomic_write(target, sink.getvalue().to_pybytes())
        except OSError as e:
            raise ResultsError(f"{target}: cannot write the results: {e.strerror or e}") from None

    def compact(self) -> None:
        """All rows in one part (sorted by index), the older parts removed once it is whole."""
        parts = self.parts()
        if len(parts) <= 1:
            return
        rows = sorted(self.read().values(), key=lambda r: (r["index"], r.get("variant") is not None,
                                                          r.get("variant") or ""))
        n = int(_PART.match(parts[-1].name).group(1)) + 1
        self._write(self.path / f"part-{n:06d}.parquet", rows)
        for part in parts:
            part.unlink(missing_ok=True)

    def write_csv(self, path: str | Path, rows: Iterable[dict]) -> None:
        """The rows as CSV (without the traces), written atomically."""
        import csv
        import io

        names = [name for name, t in self.meta["columns"] if t != "float32_list"]
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(names)
        for r in rows:
            w.writerow(["" if r.get(n) is None else repr(r[n]) if isinstance(r.get(n), float) else r[n] for n in names])
        try:
            atomic_write(path, buf.getvalue())
        except OSError as e:
            raise ResultsError(f"--csv {path}: cannot write: {e.strerror or e}") from None
