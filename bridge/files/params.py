"""Parameter files: the vehicle's stored parameters, and the formats ground stations exchange.

* MAVProxy / ArduPilot `.parm`: `NAME VALUE` per line (comma or whitespace), `#` comments.
* QGroundControl `.params`: tab-separated `SYSID COMPID NAME VALUE TYPE` with `#` header lines
  (TYPE is MAV_PARAM_TYPE: 9 REAL32, 6 INT32).

Either is read whatever the file is called; the suffix names the format written (`format_of`: the
command line refuses any other suffix; the stored file is QGC's when it ends in .params or .txt).

The stored file holds only what a ground station changed (PARAM_SET, `auvemu params import`), on
top of the configuration; values giving a node-ID parameter the node ID of another one, new or
already stored, are refused before anything is written (`ParamStore.remember`). It is written
atomically (a temporary file in the same directory, fsync, rename), so a crash mid-write leaves
the previous or the new version, never a mix. Reading is
strict: a bad line is a one-line error naming the file, the line, the parameter, the value and
what is allowed. Two node-ID parameters with the same node ID are refused the same way. A read-only
parameter (a file exported with every parameter lists them) is never loaded: at its own value it is
skipped silently, at another one it is skipped with a one-line warning naming the file, the line and
the parameter, and the rest of the file is loaded.

Beside the stored file the vehicle keeps its seed, `FILE.seed` (`ParamStore.ensure_seed`): 16
random bytes drawn at its first start with that parameter file, from which its hardware UID
(AUTOPILOT_VERSION uid, uid2) is derived, so that a restart keeps the UID and another install
differs. It sits beside the parameters rather than in them so that a run that changes no
parameter leaves the user's file as it was; ground stations never see it, and `params export`
never copies it (an exported file loaded on another vehicle does not clone its identity).
"""

from __future__ import annotations

import difflib
import re
import secrets
import sys
from pathlib import Path
from typing import Callable, Iterable, Mapping

from autopilot.params import PARAMS, RETIRED, ParamDef, ParamError, Params, node_id_clash
from bridge.files.atomic import atomic_write
from bridge.files.text import TextFileError, read_utf8, show, show_key

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


class ParamFileError(ValueError):
    pass


Warn = Callable[[str], None]


def warn_stderr(text: str) -> None:
    """The default for a parameter file's warnings: one line on stderr."""
    print(f"auvemu: warning: {text}", file=sys.stderr)


def param_type(p: ParamDef) -> int:
    return MAV_PARAM_TYPE_INT32 if p.integer else MAV_PARAM_TYPE_REAL32


def format_value(p: ParamDef, value) -> str:
    return str(int(value)) if p.integer else repr(float(value))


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


def parse(text: str, source: str, warn: Warn | None = None) -> dict[str, float | int]:
    """Parameter values from either format; ParamFileError on the first bad line. Read-only
    parameters are left out; one set to a value other than its own is reported to `warn`
    (default: stderr)."""
    params = Params()
    out: dict[str, float | int] = {}
    lines: dict[str, int] = {}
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
            raise ParamFileError(f"{source}:{lineno}: {show(raw.strip())} is not a parameter line; "
                                 "expected 'NAME VALUE' (MAVProxy) or 'SYSID COMPID NAME VALUE TYPE' (QGC)")
        try:
            number = float(value)
        except ValueError:
            raise ParamFileError(f"{source}:{lineno}: {show_key(name)}: {show(value)} is not a number") from None
        if name.upper() in RETIRED:
            (warn or warn_stderr)(f"{source}:{lineno}: {name.upper()} no longer exists ({RETIRED[name.upper()]}); "
                                  "skipped (the other parameters are loaded)")
            continue
        try:
            x = params.set(name, number, allow_readonly=True)  # read-only: at its own value only
        except ParamError as e:
            if e.reason == "unknown":
                near = difflib.get_close_matches(name.upper(), [p.name for p in PARAMS], n=1)
                hint = f" (did you mean {near[0]}?)" if near else ""
                raise ParamFileError(f"{source}:{lineno}: {e}{hint}") from None
            if e.reason != "readonly":
                raise ParamFileError(f"{source}:{lineno}: {e}") from None
            (warn or warn_stderr)(f"{source}:{lineno}: {e}; skipped (the other parameters are loaded)")
            continue
        if params.definition(name).readonly:
            continue
        out[name] = x
        lines[name] = lineno
    clash = node_id_clash(out)
    if clash is not None:
        a, b, node = clash
        first, second = sorted((a, b), key=lines.__getitem__)
        raise ParamFileError(f"{source}:{lines[second]}: {second} {node}: {first} (line {lines[first]}) has that "
                             "node ID too; every node on the bus needs its own node ID")
    return out


def read(path: str | Path, warn: Warn | None = None) -> dict[str, float | int]:
    try:
        text = read_utf8(path, "a parameter file")
    except TextFileError as e:
        raise ParamFileError(str(e)) from None
    return parse(text, str(path), warn)


# the parameter-file suffixes and their formats: ArduPilot/MAVProxy, and QGroundControl's
SUFFIXES = {".parm": "mavproxy", ".param": "mavproxy", ".params": "qgc", ".txt": "qgc"}


def format_of(path: str | Path, flag: str | None = None) -> str:
    """The format a parameter file's suffix names; ParamFileError (one line, naming `flag` and the
    file) for any other suffix, rather than writing a format the user did not ask for."""
    suffix = Path(path).suffix.lower()
    if suffix in SUFFIXES:
        return SUFFIXES[suffix]
    where = f"{flag} {path}" if flag else str(path)
    raise ParamFileError(f"{where}: unknown parameter file suffix {suffix or '(none)'!r}; expected .parm or .param "
                         "(MAVProxy, ArduPilot) or .params or .txt (QGroundControl)")


def checked_suffix(path: str | Path, flag: str | None = None) -> str | Path:
    """`path`, if its suffix names a parameter-file format (`format_of`)."""
    format_of(path, flag)
    return path


def guess_format(path: str | Path) -> str:
    """The format of the suffix; MAVProxy's for a file named otherwise (the Python API's stores)."""
    return SUFFIXES.get(Path(path).suffix.lower(), "mavproxy")


class ParamStore:
    """The vehicle's stored parameters: what ground stations changed, persisted atomically."""

    def __init__(self, path: str | Path | None, warn: Warn | None = None) -> None:
        self.path = Path(path) if path else None
        self.values: dict[str, float | int] = {}
        self.error: str | None = None  # why the last save failed (the vehicle keeps flying)
        self.warn = warn  # where the file's warnings go (None: stderr; the vehicle: STATUSTEXT)
        self.seed_path = self.path.with_name(self.path.name + ".seed") if self.path else None

    def load(self) -> dict[str, float | int]:
        if self.path is None or not self.path.exists():
            return {}
        self.values = read(self.path, self.warn)
        return dict(self.values)

    def check_seed(self) -> None:
        """Refuse (ParamFileError, one line) a seed file that holds no seed or cannot be read: the
        vehicle's hardware UID comes from it, and a new seed would give the vehicle another
        identity (ground stations key their settings and logs on it). The file is left as it is
        for the user to restore or remove; a missing one is made at the first start."""
        if self.seed_path is None or not self.seed_path.exists():
            return
        try:
            found = re.search(r"^([0-9a-f]{32})\s*$", self.seed_path.read_text("ascii"), re.M)
        except (OSError, UnicodeDecodeError) as e:
            reason = getattr(e, "strerror", None) or ("not ASCII text" if isinstance(e, UnicodeDecodeError) else e)
            raise ParamFileError(f"{self.seed_path}: cannot read the seed of the vehicle's hardware UID: {reason}; "
                                 "restore it, or remove it for a new UID") from None
        if not found:
            raise ParamFileError(f"{self.seed_path}: no seed in it (a line of 32 hex digits), and the vehicle's "
                                 "hardware UID comes from it; restore it, or remove it for a new UID")

    def ensure_seed(self) -> bytes:
        """The vehicle's seed: `FILE.seed`'s, or at the first start a new random one, written there
        atomically; without a parameter file, 16 zero bytes. A seed file that cannot be read or
        written leaves the vehicle flying with a new seed for this run (`seed_error` says why)."""
        self.seed_error: str | None = None
        if self.seed_path is None:
            return bytes(16)
        try:
            found = re.search(r"^([0-9a-f]{32})\s*$", self.seed_path.read_text("ascii"), re.M)
            if found:
                return bytes.fromhex(found.group(1))
            self.seed_error = f"{self.seed_path}: no seed in it (32 hex digits); a new one replaces it"
        except FileNotFoundError:
            pass
        except (OSError, UnicodeDecodeError) as e:
            self.seed_error = f"{self.seed_path}: cannot read: {getattr(e, 'strerror', None) or e}"
            return secrets.token_bytes(16)
        seed = secrets.token_bytes(16)
        try:
            atomic_write(self.seed_path, f"{seed.hex()}\n# the seed of this vehicle's hardware UID "
                                         f"(AUTOPILOT_VERSION uid, uid2); keep it with {self.path.name}\n")
        except OSError as e:
            self.seed_error = f"{self.seed_path}: cannot write: {e.strerror or e}"
        return seed

    def remember(self, items: Iterable[tuple[str, float | int]]) -> None:
        """Add values to the stored ones (`save` writes them). Two node-ID parameters with the same
        node ID among the stored and the new values together are refused (ParamFileError, one line
        naming both and the ID) and nothing changes: a file with them would never load again."""
        new = dict(items)
        clash = node_id_clash({**self.values, **new})
        if clash is not None:
            a, b, node = clash
            where = str(self.path) if self.path is not None else "the stored parameters"
            if a in new and b in new:
                raise ParamFileError(f"{where}: {a} and {b} would both be {node}; "
                                     "every node on the bus needs its own node ID; nothing stored")
            given, held = (a, b) if a in new else (b, a)
            raise ParamFileError(f"{where}: {given} {node} clashes with {held} {node}, already stored there; "
                                 "every node on the bus needs its own node ID; nothing stored")
        self.values.update(new)

    def forget(self) -> None:
        self.values.clear()

    def save(self) -> bool:
        if self.path is None:
            return True
        try:
            atomic_write(self.path, render(self.values, guess_format(self.path)))  # a .params file is QGC's
            self.error = None
            return True
        except OSError as e:
            self.error = f"{self.path}: {e.strerror or e}"
            return False
