"""Import paths of bridge/'s flat layout (0.1), kept working for one release.

Release 0.2 grouped bridge/ into rooms (files/, bus/, harness/, tools/). `import bridge.config`,
`from bridge import missionfile` and the rest still work, with a DeprecationWarning naming the new
home, through the finder below; they go in 0.3. An old module whose contents now live in several
new ones (missionfile's read_mission moved to files.config) is a view of all of them.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import sys
import warnings

REMOVED_IN = "0.3"

# old module -> its new home(s), the first the main one
MOVED: dict[str, tuple[str, ...]] = {
    "bridge.config": ("bridge.files.config", "bridge.files.yamlio"),
    "bridge.missionfile": ("bridge.files.mission", "bridge.files.config"),
    "bridge.paramfile": ("bridge.files.params", "bridge.files.atomic"),
    "bridge.files": ("bridge.files.text",),  # the module bridge.files is now the package; see below
    "bridge.canbus": ("bridge.bus.canbus",),
    "bridge.loopback": ("bridge.bus.loopback",),
    "bridge.memory_bus": ("bridge.bus.memory",),
    "bridge.nodes": ("bridge.bus.nodes",),
    "bridge.sim": ("bridge.harness.sim", "bridge.files.runlog"),
    "bridge.split": ("bridge.harness.split",),
    "bridge.runner": ("bridge.harness.runner",),
    "bridge.metrics": ("bridge.harness.metrics",),
    "bridge.testing": ("bridge.harness.fixtures",),
    "bridge.bench": ("bridge.tools.bench",),
    "bridge.soak": ("bridge.tools.soak",),
    "bridge.report": ("bridge.tools.report", "bridge.harness.metrics", "bridge.files.runlog", "bridge.files.text"),
    "bridge.fuzz": ("bridge.tools.fuzz.campaign", "bridge.tools.fuzz.common", "bridge.tools.fuzz.mavlink_gen",
                    "bridge.tools.fuzz.mavlink_oracle", "bridge.tools.fuzz.mavlink", "bridge.tools.fuzz.can",
                    "bridge.tools.fuzz.files"),
    "bridge.dronecan.bench_codec": ("bridge.tools.bench_codec",),
}


def _warn(old: str) -> None:
    warnings.warn(f"{old} moved to {MOVED[old][0]}; the old import path goes in auvemu {REMOVED_IN}",
                  DeprecationWarning, stacklevel=3)


class _Alias:  # a loader (importlib.abc.Loader's protocol; importlib.abc itself costs `import bridge` 90 ms)
    def __init__(self, old: str) -> None:
        self.old = old

    def create_module(self, spec):
        return None

    def exec_module(self, module) -> None:
        _warn(self.old)
        homes = [importlib.import_module(name) for name in MOVED[self.old]]
        if len(homes) == 1:  # the old name is the new module itself: monkeypatching reaches it
            sys.modules[self.old] = homes[0]
            return

        def __getattr__(attr: str):
            for home in homes:
                if hasattr(home, attr):
                    return getattr(home, attr)
            raise AttributeError(f"module {self.old!r} has no attribute {attr!r}")

        module.__getattr__ = __getattr__
        module.__dir__ = lambda: sorted({a for home in homes for a in dir(home)})
        module.__doc__ = f"Moved to {', '.join(MOVED[self.old])} (see bridge._moved)."


class _Finder:  # a meta path finder (importlib.abc.MetaPathFinder's protocol)
    def find_spec(self, name, path=None, target=None):
        if name in MOVED and name != "bridge.files":
            return importlib.machinery.ModuleSpec(name, _Alias(name))
        return None


def install() -> None:
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder())


def old_files_attr(attr: str):
    """`bridge.files.TextFileError` and the rest of the old flat module's names, from the package."""
    text = importlib.import_module("bridge.files.text")
    if hasattr(text, attr):
        warnings.warn(f"bridge.files.{attr} moved to bridge.files.text.{attr}; the old path goes in auvemu "
                      f"{REMOVED_IN}", DeprecationWarning, stacklevel=3)
        return getattr(text, attr)
    raise AttributeError(f"module 'bridge.files' has no attribute {attr!r}")
