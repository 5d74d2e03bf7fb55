"""Locks on what one process keeps: a vehicle's parameter file (and its seed beside it) and its
mission store, a campaign's results directory. Two processes writing one of them would each
overwrite the other's saves, so the second is refused in one line naming the first one's PID.

A lock is an flock(2) on a lock file beside what it guards, holding the PID of its holder. The
kernel drops the lock when its holder dies however it dies, so a lock left by a killed process
never blocks: the lock file stays, unlocked, and the next holder takes it over. A holder that
ends normally removes it (unlinked while still locked; a process that locked the old file then
sees it gone and locks the new one).
"""

from __future__ import annotations

import os
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: no locks (and no second process is refused)
    fcntl = None


class LockError(OSError):
    """A lock that cannot be taken, as one line: held by another process, or its directory missing
    or not writable."""


def lock_path(path: str | Path) -> Path:
    """The lock file of `path`: .NAME.lock beside it (hidden, as atomic_write's temporary files)."""
    p = Path(path)
    return p.parent / f".{p.name}.lock"


class FileLock:
    """The lock of one file, or of a directory's contents (`at` is then a file inside it). `what`
    names it in the refusal (`--params auvemu.parm`), `holder` what holds it (`auvemu run`), and
    `hint` what to do instead."""

    def __init__(self, at: str | Path, what: str, holder: str = "another auvemu", hint: str = "") -> None:
        self.path = Path(at)
        self.what, self.holder, self.hint = what, holder, hint
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> "FileLock":
        """Take the lock, or raise LockError; nothing is left behind by a refusal."""
        if fcntl is None or self._fd is not None:
            return self
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            except FileNotFoundError:
                raise LockError(f"{self.what}: no such directory {self.path.parent.absolute()}") from None
            except OSError as e:
                raise LockError(f"{self.what}: cannot write in {self.path.parent.absolute()}: "
                                f"{e.strerror or e}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _read_pid(fd)
                os.close(fd)
                by = f"{self.holder} (PID {pid})" if pid else self.holder
                raise LockError(f"{self.what}: in use by {by}{'; ' + self.hint if self.hint else ''}") from None
            except OSError:  # a file system without locks: as without fcntl
                os.close(fd)
                return self
            try:
                same = os.path.samestat(os.stat(self.path), os.fstat(fd))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # removed by its last holder between our open and our lock: take the new one
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            if os.path.samestat(os.stat(self.path), os.fstat(fd)):
                os.unlink(self.path)  # still locked: whoever opened it meanwhile sees it gone
        except OSError:
            pass
        finally:
            os.close(fd)

    def __enter__(self) -> "FileLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None
