"""The full-rate run log (`run.csv`, `auvemu mission --log`): one row per control tick, the
columns of LOG_COLUMNS, floats in repr form so that the same mission and seed give a
byte-identical file. `item` is the number of the mission item being run (from 1, as every report
numbers items), 0 when no mission runs (not in AUTO, or disarmed). nis_*: the navigation
filter's normalised innovation squared per sensor at the tick (the innovation squared over its
predicted variance: 1 on average for a consistent filter), NaN without one."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Sequence

from bridge.files.text import OutputError

LOG_COLUMNS = (
    "t_s", "heading_deg", "setpoint_deg", "heading_ref_deg", "sway_mps", "yaw_rate_dps", "surge_mps",
    "rudder_cmd_deg", "rudder_deg", "s", "s_c", "north_m", "east_m", "prop_radps", "mode", "armed", "item",
    "est_heading_deg", "est_yaw_rate_dps", "est_gyro_bias_dps",
    "nis_heading", "nis_yaw_rate", "nis_velocity",
)


def _csv_cell(x):
    return repr(x) if isinstance(x, float) else x


class CsvSink:
    """The full-rate log streamed to a file as the run goes (for runs too long to keep in memory).
    A file that cannot be opened or written (disk full, read-only directory) stops the log, not the
    vehicle: `failed` says why, and the vehicle tells the ground station."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.failed: str | None = None
        try:
            self._f = open(self.path, "w", newline="")
        except OSError as e:
            self.failed = f"cannot open: {e.strerror or e}"
            return
        self._w = csv.writer(self._f)
        self._safe(lambda: self._w.writerow(LOG_COLUMNS))

    def _safe(self, fn) -> None:
        if self.failed:
            return
        try:
            fn()
        except (OSError, ValueError) as e:
            self.failed = str(e)

    def write(self, row: tuple) -> None:
        self._safe(lambda: self._w.writerow([_csv_cell(x) for x in row]))

    def close(self) -> None:
        if hasattr(self, "_f"):
            try:
                self._f.close()
            except (OSError, ValueError) as e:
                self.failed = self.failed or str(e)


def write_csv(path: str | Path, rows: Sequence[tuple]) -> None:
    """The full-rate log; floats in repr form so that equal runs give byte-identical files."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    try:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(LOG_COLUMNS)
            for row in rows:
                w.writerow([_csv_cell(x) for x in row])
        tmp.replace(p)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{p}: cannot write the log: {e.strerror or e}") from None
