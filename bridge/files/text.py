"""Reading a user's text file with one-line errors (the file, and what is wrong)."""

from __future__ import annotations

import reprlib
from pathlib import Path


class OutputError(OSError):
    """An output file that cannot be written; carries a one-line message."""


class TextFileError(ValueError):
    pass


def read_utf8(path: str | Path, expected: str) -> str:
    """The file's text; TextFileError naming the file if it cannot be read or is not UTF-8."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except IsADirectoryError:
        raise TextFileError(f"{show_path(p)}: is a directory; expected {expected}") from None
    except OSError as e:
        raise TextFileError(f"{show_path(p)}: cannot read: {e.strerror or e}") from None
    except ValueError:  # a name with a NUL byte in it (a `vehicle:` key can hold anything)
        raise TextFileError(f"{show_path(p)}: cannot read: a file name cannot hold a NUL byte") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise TextFileError(f"{p}: not UTF-8 text (byte {e.start}); expected {expected}") from None


def _repr_limits(limit: int) -> reprlib.Repr:
    r = reprlib.Repr()
    r.maxlevel, r.maxdict, r.maxlist, r.maxtuple, r.maxset, r.maxfrozenset = 3, 4, 6, 6, 4, 4
    r.maxstring = r.maxother = r.maxlong = limit
    return r


_REPR = _repr_limits(60)


def show(value, limit: int = 60) -> str:
    """`value` as an error message shows it: its repr, on one line (newlines and other control
    characters escaped), at most `limit` characters, and cheap for any value a hostile file holds
    (a megabyte string, a list nested a thousand deep, an integer of ten thousand digits)."""
    r = _REPR if limit == 60 else _repr_limits(limit)
    try:
        s = r.repr(value)
    except (ValueError, RecursionError):  # an int too long to print, say
        s = f"<{type(value).__name__}>" if not isinstance(value, int) else f"<an integer of {value.bit_length()} bits>"
    return s if len(s) <= limit else s[:limit - 3] + "..."


def show_key(key) -> str:
    """A mapping key as an error message's key path shows it: plain if it is a short printable
    string, else quoted by `show` (a key may hold a newline, or be a number or null)."""
    if isinstance(key, str) and key.isprintable() and 0 < len(key) <= 40:
        return key
    return show(key, 40)


def one_line(text: str, limit: int = 200) -> str:
    """Text for a one-line message: control characters escaped, at most `limit` characters."""
    s = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[: limit + 1])
    return s if len(s) <= limit else s[:limit - 3] + "..."


def show_path(path) -> str:
    """A file's name as messages start with it: as it is, unless it holds control characters or
    is absurdly long (a name taken from a hostile file's `vehicle:` key)."""
    s = str(path)
    return s if s.isprintable() and len(s) <= 300 else show(s, 200)


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """`n` and the noun in the number it takes: "1 task overrun", "2 task overruns"."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"
