"""`auvemu params list|export|import`: the parameter table, and the parameter files."""

from __future__ import annotations

from bridge.cli.common import UsageError
from bridge.files.text import counted


def _kept_file_lock(path: str):
    """The lock `auvemu run` holds on its parameter file (bridge/files/lock.py), for an import into it."""
    from bridge.files.lock import FileLock, LockError, lock_path

    lock = FileLock(lock_path(path), f"--params {path}", holder="a running auvemu vehicle",
                    hint="it keeps its parameters there and would overwrite the import; stop it first, or set "
                         "them from a ground station")
    try:
        return lock.acquire()
    except LockError as e:
        raise UsageError(str(e)) from None


def cmd_params(args) -> int:
    from autopilot.params import PARAMS, Params, node_id_problem
    from bridge.files import params as paramfile
    from bridge.files.atomic import atomic_write

    if args.action == "list":
        if args.file:
            raise UsageError(f"params list: unexpected argument {args.file}; the stored values come from --params FILE")
        stored = {}
        if args.params != "none":
            try:
                stored = paramfile.ParamStore(paramfile.checked_suffix(args.params, "--params")).load()
            except paramfile.ParamFileError as e:
                raise UsageError(str(e)) from None
        if stored:
            print(f"# {len(stored)} stored in {args.params} (marked *, their default after the description); "
                  "the others at their default")
        elif args.params != "none":
            print(f"# none stored in {args.params}: every parameter at its default")
        for p in PARAMS:
            flags = " (reboot)" if p.reboot_required else ""
            mark = "*" if p.name in stored else " "
            value = stored.get(p.name, p.default)
            print(f"{p.name:<16}{mark}{p.display(value):>11} {p.unit:<8} autopilot.{p.yaml:<34} {p.allowed()}{flags}")
            default = f" (default {p.display(p.default)})" if p.name in stored else ""
            print(f"{'':18}{p.doc}{default}")
        return 0
    if not args.file:
        raise UsageError(f"params {args.action}: give the FILE to {'write' if args.action == 'export' else 'read'}")
    if args.params == "none" and not (args.action == "export" and args.all):  # `run --params none`: no file
        raise UsageError(f"params {args.action}: --params none names no parameter file; give the vehicle's "
                         "(default ./auvemu.parm)")
    try:
        store = paramfile.ParamStore(None if args.params == "none" else paramfile.checked_suffix(args.params, "--params"))
        if not (args.action == "export" and args.format):
            paramfile.format_of(args.file)  # an unknown suffix is refused, not taken for MAVProxy's
        stored = store.load()
        if args.action == "export":
            values = Params(values=stored).as_dict() if args.all else stored
            fmt = args.format or paramfile.format_of(args.file)
            try:
                atomic_write(args.file, paramfile.render(values, fmt))
            except OSError as e:
                raise UsageError(f"{args.file}: cannot write: {e.strerror or e}") from None
            print(f"wrote {counted(len(values), 'parameter')} to {args.file} ({fmt} format)")
        else:
            values = paramfile.read(args.file)
            merged = {**{p.name: p.default for p in PARAMS}, **stored, **values}  # what the vehicle would start with
            problem = node_id_problem(merged)
            if problem:
                raise UsageError(f"{args.file}: {problem} (with the defaults and the values stored in {args.params}); "
                                 "nothing imported")
            with _kept_file_lock(args.params):  # a running vehicle's file is its own: refused, naming it
                store.remember(values.items())
                if not store.save():
                    raise UsageError(f"cannot save: {store.error}")
            print(f"imported {counted(len(values), 'parameter')} from {args.file} into {args.params}")
    except paramfile.ParamFileError as e:
        raise UsageError(str(e)) from None
    return 0


def register(sub, name: str) -> None:
    p = sub.add_parser(name, help="the parameter table; export or import parameter files",
                       usage="auvemu params list [--params FILE]\n"
                             "       auvemu params export FILE [--params FILE] [--format mavproxy|qgc] [--all]\n"
                             "       auvemu params import FILE [--params FILE]",
                       description="The parameter table and the parameter files. list: every parameter with its value, unit, range and YAML key; the values "
                                   "stored in --params FILE (those set from a ground station or imported) are "
                                   "marked, with their default. export/import: the stored parameters (with --all, "
                                   "every parameter) to or from a MAVProxy .parm or QGroundControl .params file.")
    p.add_argument("action", choices=("list", "export", "import"), help="what to do")
    p.add_argument("file", nargs="?", metavar="FILE", help="export: the file to write; import: the file to read "
                                                           "(.parm/.param MAVProxy, .params/.txt QGroundControl)")
    p.add_argument("--params", default="auvemu.parm", metavar="FILE",
                   help="the vehicle's stored parameters, as `auvemu run --params` keeps them (default: "
                        "./%(default)s)")
    p.add_argument("--format", choices=("mavproxy", "qgc"),
                   help="export format (default: from FILE's suffix: .parm/.param mavproxy, .params/.txt qgc)")
    p.add_argument("--all", action="store_true", help="export every parameter, not only the stored ones")
    p.set_defaults(func=cmd_params)
