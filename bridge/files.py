"""Reading a user's text file with one-line errors (the file, and what is wrong)."""

from __future__ import annotations

from pathlib import Path


class TextFileError(ValueError):
    pass


def read_utf8(path: str | Path, expected: str) -> str:
    """The file's text; TextFileError naming the file if it cannot be read or is not UTF-8."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise TextFileError(f"{p}: cannot read: {e.strerror or e}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise TextFileError(f"{p}: not UTF-8 text (byte {e.start}); expected {expected}") from None
