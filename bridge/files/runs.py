"""The vehicle's onboard logs: the runs kept in `--log-dir DIR`.

    DIR/run.json, mavlink.tlog, run.csv, can.log     the run being written (or the last one)
    DIR/run-0001/  run.json, mavlink.tlog, ...       an earlier run, closed
    DIR/run-0002/  ...

The current run writes where `--log-dir` has always put its files. At the next start, before its
files are opened, they are moved (renamed, not copied) into the next `run-NNNN` directory, one
above the highest there, so a run's number never changes while it is kept (`archive_previous`). A
file at the top that is a symbolic link is the user's redirection (to another disk, /dev/null)
and is left where it is, not archived. `run.json` says when the run started (UTC), and by which
vehicle and version.

What a ground station calls a log is one closed run, a `run-NNNN` directory. The run being
written is held back until it is closed: a growing tlog and CSV have no final size, and a
download of them would be torn. It is offered from the next start on. One vehicle per log
directory.

A log reaches a ground station as one file: an uncompressed POSIX (ustar) tar archive of the run's
files in name order, made on the fly from the files on disk (`RunArchive`, no copy): byte for
byte what Python's `tarfile` writes for the same members (`tests/mavlink/test_logs.py` proves
it), so `tar xf` or any archive tool opens a downloaded log. Its size and date are true: the
members with their headers, and the run's start.

Only real directories named `run-NNNN` (not symlinks) and the regular files in them (not
symlinks, not subdirectories) are logs: nothing a link points at is ever listed, read or erased.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import tarfile
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

RUN_RE = re.compile(r"^run-(\d{4,9})$")
MANIFEST = "run.json"
BLOCK = tarfile.BLOCKSIZE  # 512
RECORD = tarfile.RECORDSIZE  # 10240: tarfile pads an archive to a whole record


def run_name(number: int) -> str:
    return f"run-{number:04d}"


def _is_run_dir(entry: os.DirEntry) -> int | None:
    found = RUN_RE.match(entry.name)
    if not found:
        return None
    try:
        if not entry.is_dir(follow_symlinks=False):
            return None
    except OSError:
        return None
    return int(found.group(1))


def run_numbers(log_dir: Path) -> list[tuple[int, Path]]:
    """(number, path) of every run directory in `log_dir`, in number order."""
    out = []
    try:
        with os.scandir(log_dir) as it:
            for entry in it:
                n = _is_run_dir(entry)
                if n is not None:
                    out.append((n, Path(entry.path)))
    except OSError:
        return []
    return sorted(out)


RUN_FILES = (MANIFEST, "mavlink.tlog", "run.csv", "can.log")  # what a run writes at the top of DIR


def archive_previous(log_dir: Path) -> Path | None:
    """Move the previous run's files (regular files only) from the top of `log_dir` into the next
    run directory; that directory, or None if there was nothing to move. OSError if it cannot."""
    files = []
    for name in RUN_FILES:
        try:
            st = os.lstat(log_dir / name)
        except OSError:
            continue
        if stat.S_ISREG(st.st_mode):
            files.append(name)
    if not files:
        return None
    numbers = run_numbers(log_dir)
    n = numbers[-1][0] + 1 if numbers else 1
    while True:
        path = log_dir / run_name(n)
        try:
            path.mkdir()
            break
        except FileExistsError:  # something else of that name (a file, a link): the next number
            n += 1
    if MANIFEST not in files:  # a run from before run.json: its start is its oldest file's date
        oldest = min(os.lstat(log_dir / f).st_mtime for f in files)
        write_manifest(path, oldest, {"note": "recorded before run.json; started_utc is its oldest file's date"})
    for name in files:
        os.replace(log_dir / name, path / name)
    return path


def write_manifest(directory: Path, start_unix_s: float, about: dict) -> None:
    started = datetime.fromtimestamp(start_unix_s, timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    manifest = {"started_utc": started, "started_unix_s": round(start_unix_s, 3), **about}
    target = directory / MANIFEST
    if target.is_symlink():
        return
    target.write_text(json.dumps(manifest, indent=2) + "\n")


@dataclass(frozen=True)
class Member:
    name: str
    size: int
    mtime: int
    header: bytes  # the member's tar header block(s)
    offset: int  # where its header starts in the archive


class RunArchive:
    """One run as a tar archive, read at any offset without building it. The members are fixed
    when it is made (names, sizes, dates): a file that changed since reads as what it was then
    (cut, or padded with zeros), so the archive's size never moves under a download."""

    def __init__(self, path: Path) -> None:
        self.path = path
        members: list[Member] = []
        offset = 0
        names = []
        try:
            with os.scandir(path) as it:
                for entry in it:
                    try:
                        st = entry.stat(follow_symlinks=False)
                    except OSError:
                        continue
                    if stat.S_ISREG(st.st_mode):
                        names.append((entry.name, st.st_size, int(st.st_mtime)))
        except OSError:
            pass
        for name, size, mtime in sorted(names):
            info = tarfile.TarInfo(name)
            info.size, info.mtime, info.mode, info.type = size, mtime, 0o644, tarfile.REGTYPE
            info.uname = info.gname = ""
            header = info.tobuf(format=tarfile.USTAR_FORMAT, encoding="utf-8", errors="strict")
            members.append(Member(name, size, mtime, header, offset))
            offset += len(header) + _padded(size)
        self.members = members
        end = offset + 2 * BLOCK
        self.size = -(-end // RECORD) * RECORD

    def read(self, offset: int, count: int) -> bytes:
        """`count` bytes from `offset` (fewer at the end; b"" beyond it)."""
        if offset >= self.size or count <= 0:
            return b""
        count = min(count, self.size - offset)
        out = bytearray()
        pos = offset
        for m in self.members:
            data_at = m.offset + len(m.header)
            end = data_at + _padded(m.size)
            if pos >= end:
                continue
            if pos < data_at:
                piece = m.header[pos - m.offset:pos - m.offset + count - len(out)]
                out += piece
                pos += len(piece)
                if len(out) == count:
                    return bytes(out)
            want = min(end - pos, count - len(out))
            out += self._file_bytes(m, pos - data_at, want)
            pos += want
            if len(out) == count:
                return bytes(out)
        out += bytes(count - len(out))  # the end-of-archive blocks and the record padding
        return bytes(out)

    def _file_bytes(self, m: Member, at: int, n: int) -> bytes:
        """n bytes of member m's data area from `at`: the file, then zeros (padding)."""
        data = b""
        if at < m.size:
            want = min(n, m.size - at)
            data = read_regular(self.path / m.name, at, want)
            if len(data) < want:  # shrunk since: what it was is gone, zeros keep the layout
                data += bytes(want - len(data))
        return data + bytes(n - len(data))


def _padded(size: int) -> int:
    return -(-size // BLOCK) * BLOCK


def read_regular(path: Path, offset: int, count: int) -> bytes:
    """Bytes of a regular file, never through a symbolic link (O_NOFOLLOW); b"" if it is gone."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return b""
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return b""
        return os.pread(fd, count, offset)
    except OSError:
        return b""
    finally:
        os.close(fd)


@dataclass(frozen=True)
class LogEntry:
    log_id: int  # 0..N-1: the log protocol's IDs for a generic autopilot, as PX4 numbers them (ArduPilot's
    # are 1..N, and QGroundControl's LogDownloadController adds that offset for ArduPilot only)
    number: int  # the run's own number (its directory)
    path: Path
    time_utc: int  # the run's start, UNIX seconds
    size: int  # of its archive


class RunStore:
    """The closed runs in `log_dir` (its run-NNNN directories), as numbered logs; the run being
    written is at the top of `log_dir`, never among them."""

    def __init__(self, log_dir: Path | None) -> None:
        self.log_dir = log_dir
        self._archives: dict[Path, tuple[tuple, RunArchive]] = {}

    def closed_runs(self) -> list[tuple[int, Path]]:
        if self.log_dir is None:
            return []
        return run_numbers(self.log_dir)

    def archive(self, path: Path) -> RunArchive:
        """The run's archive, made once and kept while the directory's files stay as they were."""
        key = _signature(path)
        cached = self._archives.get(path)
        if cached is not None and cached[0] == key:
            return cached[1]
        arch = RunArchive(path)
        self._archives[path] = (key, arch)
        return arch

    def entries(self) -> list[LogEntry]:
        out = []
        for i, (n, path) in enumerate(self.closed_runs()):
            out.append(LogEntry(i, n, path, _started(path), self.archive(path).size))
        return out

    def erase(self) -> tuple[int, list[str]]:
        """Remove every closed run (never the one being written, at the top of the directory);
        (how many, what could not be removed)."""
        removed, failed = 0, []
        for _, path in self.closed_runs():
            try:
                if path.is_symlink() or not path.is_dir():
                    continue
                shutil.rmtree(path)
                removed += 1
            except OSError as e:
                failed.append(f"{path.name}: {e.strerror or e}")
        self._archives.clear()
        return removed, failed


def _signature(path: Path) -> tuple:
    try:
        with os.scandir(path) as it:
            return tuple(sorted((e.name, e.stat(follow_symlinks=False).st_size,
                                 e.stat(follow_symlinks=False).st_mtime_ns) for e in it))
    except OSError:
        return ()


def _started(path: Path) -> int:
    """The run's start (UNIX s): from its run.json, else its directory's date."""
    data = read_regular(path / MANIFEST, 0, 65536)
    try:
        value = json.loads(data.decode("utf-8")).get("started_unix_s")
        if isinstance(value, (int, float)) and 0 <= value < 2**32:
            return int(value)
    except (ValueError, UnicodeDecodeError, AttributeError):
        pass
    try:
        return max(0, min(2**32 - 1, int(path.stat().st_mtime)))
    except OSError:
        return 0
