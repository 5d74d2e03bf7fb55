"""Parameter files: the vehicle's stored parameters, and the formats ground stations exchange.

* MAVProxy / ArduPilot `.parm`: `NAME VALUE` per line (comma or whitespace), `#` comments.
* QGroundControl `.params`: tab-separated `SYSID COMPID NAME VALUE TYPE` with `#` header lines
  (TYPE is MAV_PARAM_TYPE: 9 REAL32, 6 INT32).

The stored file holds only what a ground station changed (PARAM_SET, `auvemu params import`), on
top of the configuration; it is written atomically (a temporary file in the same directory, fsync,
rename), so a crash mid-write leaves the previous or the new version, never a mix. Reading is
strict: a bad line is a one-line error naming the file, the line, the parameter, the value and
what is allowed.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterable, Mapping

from autopilot.params import PARAMS, ParamDef, ParamError, Params
from bridge.files import TextFileError, read_utf8

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


class ParamFileError(ValueError):
    pass


def param_type(p: ParamDef) -> int:
    return MAV_PARAM_TYPE_INT32 if p.integer else MAV_PARAM_TYPE_REAL32


def format_value(p: ParamDef, value) -> str:
    return str(int(value)) if p.integer else repr(float(value))


def atomic_write(path: str | Path, text: str) -> None:
    """Replace `path` with `text` so that readers see the old file or the new one, whole."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:  # make the rename itself durable
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def render(values: Mapping[str, float | int], fmt: str = "mavproxy", sysid: int = 1, compid: int = 1) -> str:
    defs = {p.name: p for p in PARAMS}
    names = [p.name for p in PARAMS if p.name in values]
    if fmt == "qgc":
        lines = [f"# Onboard parameters for Vehicle {sysid}", "#",
                 "# Stack: auvemu", "#", "# MAV ID  COMPONENT ID  PARAM NAME  VALUE (FLOAT)  TYPE"]
        lines += [f"{sysid}\t{compid}\t{n}\t{format_value(defs[n], values[n])}\t{param_type(defs[n])}" for n in names]
    else:
        lines = ["# auvemu parameters (MAVProxy/ArduPilot .parm format)"]
        lines += [f"{n:<16} {format_value(defs[n], values[n])}" for n in names]
    return "\n".join(lines) + "\n"


def parse(text: str, source: str) -> dict[str, float | int]:
    """Parameter values from either format; ParamFileError on the first bad line."""
    params = Params()
    out: dict[str, float | int] = {}
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.split("\t") if "\t" in line else line.replace(",", " ").split()
        fields = [f.strip() for f in fields if f.strip()]
        if len(fields) >= 4:  # QGC: sysid compid name value [type]
            name, value = fields[2], fields[3]
        elif len(fields) == 2:
            name, value = fields
        else:
            raise ParamFileError(f"{source}:{lineno}: {raw.strip()!r} is not a parameter line; "
                                 "expected 'NAME VALUE' (MAVProxy) or 'SYSID COMPID NAME VALUE TYPE' (QGC)")
        try:
            number = float(value)
        except ValueError:
            raise ParamFileError(f"{source}:{lineno}: {name}: {value!r} is not a number") from None
        try:
            out[name] = params.set(name, number, allow_readonly=True)
        except ParamError as e:
            raise ParamFileError(f"{source}:{lineno}: {e}") from None
    return out


def read(path: str | Path) -> dict[str, float | int]:
    try:
        text = read_utf8(path, "a parameter file")
    except TextFileError as e:
        raise ParamFileError(str(e)) from None
    return parse(text, str(path))


def guess_format(path: str | Path) -> str:
    return "qgc" if Path(path).suffix.lower() in (".params", ".txt") else "mavproxy"


class ParamStore:
    """The vehicle's stored parameters: what ground stations changed, persisted atomically."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path else None
        self.values: dict[str, float | int] = {}
        self.error: str | None = None  # why the last save failed (the vehicle keeps flying)

    def load(self) -> dict[str, float | int]:
        if self.path is None or not self.path.exists():
            return {}
        self.values = read(self.path)
        return dict(self.values)

    def remember(self, items: Iterable[tuple[str, float | int]]) -> None:
        self.values.update(items)

    def forget(self) -> None:
        self.values.clear()

    def save(self) -> bool:
        if self.path is None:
            return True
        try:
            atomic_write(self.path, render(self.values))
            self.error = None
            return True
        except OSError as e:
            self.error = f"{self.path}: {e.strerror or e}"
            return False
