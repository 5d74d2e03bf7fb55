"""The files auvemu ships beside its code: the default configuration, the vehicles and the
missions of the repository's `config/` (and whatever folders join them there, such as campaigns
and fleets). Every module finds them here, by name, and nowhere else.

Installed, they are the package data of `bridge.files.data`: pyproject.toml maps that package to
the repository's `config/`, so `pip install .` puts them under `bridge/files/data/` and no
top-level package named `config` lands in site-packages. They are found with importlib.resources.
A source tree that is not installed (or is installed in editable mode, whose finder cannot map a
package without an `__init__.py`) has no such package: there, they are the `config/` beside
`bridge/`.
"""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

PACKAGE = "bridge.files.data"
SOURCE_DIR = Path(__file__).resolve().parents[2] / "config"


@functools.cache
def shipped_dir() -> Path:
    """The folder of the shipped files, as a real path: configuration files name each other by
    relative paths (a mission's `vehicle: ../vehicles/nps_auv2.yaml`), so they are read in place."""
    try:
        data = resources.files(PACKAGE)
    except ModuleNotFoundError:  # a source tree run as it is, or an editable install
        return SOURCE_DIR
    if isinstance(data, Path):
        return data
    # config/ has no __init__.py, so the installed package is a namespace package and
    # importlib.resources hands a MultiplexedPath over its one folder; its entries are real paths.
    for entry in data.iterdir():
        if isinstance(entry, Path):
            return entry.parent
    raise RuntimeError(f"{PACKAGE}: the shipped files are not in a folder on disk ({data}); "
                       "install auvemu with pip (it never installs zipped)")


def shipped(*parts: str) -> Path:
    """A shipped file or folder, e.g. shipped("missions", "box_loop.yaml")."""
    return shipped_dir().joinpath(*parts)


def shipped_names(folder: str) -> list[str]:
    """The names of the shipped files of one folder (config/FOLDER/NAME.yaml), sorted."""
    return sorted(p.stem for p in shipped(folder).glob("*.yaml"))


def shipped_missions() -> list[str]:
    """The names of the shipped missions (config/missions/NAME.yaml), sorted."""
    return shipped_names("missions")


# what a file named by the folder it would be shipped in is expected to be, as messages say it
EXPECTED = {"missions": "a mission file (.yaml, .plan or WPL)", "fleets": "a fleet file (.yaml)",
            "campaigns": "a campaign file (.yaml)", "vehicles": "a vehicle file (.yaml)"}


def path_or_shipped(arg: str, folder: str, what: str) -> Path:
    """A file named on the command line: the path as given, else a shipped file of `folder` by its
    name (paper_step, or paper_step.yaml), wherever auvemu is installed. Neither: ValueError, one
    line: a directory is said to be one; anything else gets 'did you mean' and the shipped names."""
    p = Path(arg)
    if p.is_file():
        return p
    return _shipped_or_refuse(arg, folder, what, p)


def relative_or_shipped(value: str, base_dir: Path, folder: str, what: str) -> Path:
    """A file that a file names (a fleet's or a campaign's `mission:`): the path relative to
    `base_dir` (the naming file's folder) if it is there, else a shipped file of `folder` by its
    name. Not a bare name (it has a folder), or a bare file name with a suffix that is no shipped
    file's: the relative path, for the caller to report as missing. A directory, or a bare name
    without a suffix that is neither: ValueError, one line as path_or_shipped's."""
    p = base_dir / value
    if p.is_dir():
        return _shipped_or_refuse(value, folder, what, p)
    if p.exists() or Path(value).name != value:
        return p
    if value.removesuffix(".yaml") in shipped_names(folder) or Path(value).suffix == "":
        return _shipped_or_refuse(value, folder, what, p)
    return p


def _shipped_or_refuse(arg: str, folder: str, what: str, looked: Path) -> Path:
    """The shipped file `arg` names; ValueError if none: `looked` (where `arg` was looked for as a
    path) is a directory, or 'did you mean' and the shipped names."""
    import difflib

    names = shipped_names(folder)
    name = arg.removesuffix(".yaml")
    if name in names:
        return shipped(folder, f"{name}.yaml")
    if looked.is_dir():
        where = "" if looked == Path(arg) else f" ({looked})"
        raise ValueError(f"{arg}: is a directory{where}; expected {EXPECTED.get(folder, f'a {what} file')}")
    near = difflib.get_close_matches(arg, names, n=1)
    hint = f"did you mean '{near[0]}'? " if near else ""
    raise ValueError(f"{arg}: no such {what} file, nor a shipped {what}; {hint}shipped: {', '.join(names) or 'none'}")
