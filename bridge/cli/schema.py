"""`auvemu schema [KIND]`: the JSON Schema of a kind of file users edit (bridge/files/schema.py)."""

from __future__ import annotations

import sys
from pathlib import Path

from bridge.cli.common import UsageError, _writable_output


def cmd_schema(args) -> int:
    from bridge.files import schema
    from bridge.files.atomic import atomic_write

    if args.kind is None:
        if args.out:
            raise UsageError("schema --out: name the KIND to write, or all (auvemu schema all --out DIR)")
        for k in schema.kinds():
            also = f" (also: {', '.join(k.aliases)})" if k.aliases else ""
            print(f"{k.name:<10} {k.title}{also}; shipped as {k.path}")
        return 0
    if args.kind == "all":
        if not args.out:
            raise UsageError("schema all: give --out DIR, the directory to write every schema in")
        d = Path(args.out)
        if d.exists() and not d.is_dir():
            raise UsageError(f"--out {args.out}: not a directory; `schema all` writes one file per kind in a directory")
        targets = [(k, d / k.file_name) for k in schema.kinds()]
    else:
        try:
            k = schema.kind(args.kind)
        except schema.SchemaKindError as e:
            raise UsageError(str(e)) from None
        if args.out is None:
            sys.stdout.write(schema.render(k))
            return 0
        _writable_output(args.out, "--out", in_place=False)
        targets = [(k, Path(args.out))]
    for k, path in targets:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(path, schema.render(k))
        except OSError as e:
            raise UsageError(f"--out {args.out}: cannot write {path}: {e.strerror or e}") from None
        print(f"wrote the {k.name} schema to {path}")
    return 0


def register(sub, name: str) -> None:
    sc = sub.add_parser(name, help="JSON Schema of a kind of file, for editors (docs/schema.md)",
                        usage="auvemu schema [KIND] [--out FILE]",
                        description="Print the JSON Schema (draft 2020-12) of a kind of file users edit, generated "
                                    "from the schema tables: config (configuration and mission files; also "
                                    "'configuration', 'mission'), vehicle, fleet or campaign. Without KIND: list "
                                    "the kinds and where the shipped schemas are. 'all --out DIR' writes every "
                                    "kind's schema into DIR.")
    sc.add_argument("kind", nargs="?", metavar="KIND",
                    help="config (also configuration, mission), vehicle, fleet, campaign, or all")
    sc.add_argument("--out", metavar="FILE", help="write the schema to FILE (with all: a directory) (default: stdout)")
    sc.set_defaults(func=cmd_schema)
