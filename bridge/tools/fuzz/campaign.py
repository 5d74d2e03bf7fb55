"""The long fuzz campaign (`auvemu fuzz`): every harness for N inputs, one JSON summary, and
the coverage-guided engine (`--engine atheris`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from bridge.tools.fuzz.can import CanHarness
from bridge.tools.fuzz.common import Report
from bridge.tools.fuzz.files import FileHarness
from bridge.tools.fuzz.mavlink import MavlinkHarness
from bridge.tools.fuzz.services import ServicesHarness
from bridge.tools.progress import quiet_option




TARGETS = ("mavlink", "can", "files", "services")
DEFAULT_INPUTS = {"mavlink": 100_000, "can": 100_000, "files": 2_000, "services": 50_000}


def fuzz_mavlink(n_inputs: int, seed: int = 0, progress=None) -> list[Report]:
    """MAVLink: three fifths without signing, two fifths with (a vehicle started with a key)."""
    out = []
    for signing, n in ((False, n_inputs - 2 * n_inputs // 5), (True, 2 * n_inputs // 5)):
        if n <= 0:
            continue
        h = MavlinkHarness(seed + int(signing), signing=signing)
        try:
            out.append(h.run(n, progress))
        finally:
            h.close()
    return out


def fuzz_can(n_inputs: int, seed: int = 0, progress=None) -> list[Report]:
    """DroneCAN: half with spoofed nodes and bus faults, a quarter spoofing only, and a quarter of
    foreign traffic only, checked against a twin vehicle that hears none of it."""
    out = []
    parts = ((dict(spoof=True, faults=True), n_inputs - 2 * (n_inputs // 4)),
             (dict(spoof=True, faults=False), n_inputs // 4),
             (dict(spoof=False, faults=False, twin=True), n_inputs // 4))
    for i, (kw, n) in enumerate(parts):
        if n <= 0:
            continue
        h = CanHarness(seed + i, **kw)
        try:
            out.append(h.run(n, progress))
        finally:
            h.close()
    return out


def fuzz_files(n_inputs: int, seed: int = 0, save: Path | None = None, progress=None) -> list[Report]:
    h = FileHarness(seed)
    try:
        report = h.run(n_inputs, progress)
        if save is not None and h.saved:
            save.mkdir(parents=True, exist_ok=True)
            for name, data in h.saved.items():
                (save / name).write_bytes(data)
        return [report]
    finally:
        h.close()


def fuzz_services(n_inputs: int, seed: int = 0, progress=None) -> list[Report]:
    """MAVLink FTP and the log protocol, against a vehicle with closed runs and a secret beside them."""
    h = ServicesHarness(seed)
    try:
        return [h.run(n_inputs, progress)]
    finally:
        h.close()


class _Progress:
    """The campaign's progress bar: inputs fed over all targets, and findings so far."""

    def __init__(self, total: int, quiet: bool) -> None:
        from bridge.tools.progress import Bar

        self.bar = Bar("fuzz", total=total, unit=" inputs", quiet=quiet)
        self.reports: dict[int, Report] = {}  # each harness's report, as it grows

    def __call__(self, report: Report) -> None:
        self.reports[id(report)] = report
        rs = self.reports.values()
        self.bar.set(sum(r.inputs for r in rs), desc=f"fuzz {report.target}",
                     postfix=lambda: f"{sum(r.exceptions + r.violations for r in rs)} findings")

    @property
    def hook(self):
        return self if self.bar.active else None


def summary(reports: list[Report], wall_time_s: float) -> dict:
    return {
        "ok": all(r.ok for r in reports),
        "inputs": sum(r.inputs for r in reports),
        "refusals": sum(r.refusals for r in reports),
        "exceptions": sum(r.exceptions for r in reports),
        "violations": sum(r.violations for r in reports),
        "wall_time_s": round(wall_time_s, 3),
        "inputs_per_s": round(sum(r.inputs for r in reports) / wall_time_s) if wall_time_s > 0 else None,
        "targets": [r.as_dict() for r in reports],
    }


class _AtherisCampaign:
    """One persistent vehicle per target; each libFuzzer input is decoded into one of them. The
    first byte picks the target (and the form: raw MAVLink bytes, or a valid-CRC packet of a
    message the vehicle handles built around the rest, so that coverage reaches the handlers)."""

    def __init__(self, targets: tuple[str, ...], seed: int, n_inputs: int) -> None:
        self.targets = targets
        self.n = n_inputs
        self.done = 0
        self.start = time.perf_counter()
        self.mav = MavlinkHarness(seed, per_tick=16) if "mavlink" in targets else None
        self.can = CanHarness(seed, spoof=True, faults=False, flood_fps=0.0) if "can" in targets else None
        self.files = FileHarness(seed, simulate_every=0) if "files" in targets else None
        self.services = ServicesHarness(seed) if "services" in targets else None
        self._fed = 0

    def reports(self) -> list[Report]:
        return [h.report for h in (self.mav, self.can, self.files, self.services) if h is not None]

    def _summary(self) -> dict:
        for h in (self.mav, self.can, self.files):
            if h is not None:
                h.fill()
                h.report.wall_time_s = time.perf_counter() - self.start
                if getattr(h, "emu", None) is not None:  # the vehicle ran from time 0
                    h.report.sim_time_s = h.emu.now_s
        return summary(self.reports(), time.perf_counter() - self.start)

    def one(self, data: bytes) -> None:
        if not data:
            return
        before = sum(r.exceptions + r.violations for r in self.reports())
        target = self.targets[data[0] % len(self.targets)]
        body = data[1:]
        if target == "mavlink":
            self._mavlink(data[0] // len(self.targets), body)
        elif target == "can":
            self._can(body)
        elif target == "services":
            self.services.feed_raw(body)
        else:
            self.files.one(FileHarness.KINDS[(data[0] // len(self.targets)) % len(FileHarness.KINDS)], body)
        self.done += 1
        after = sum(r.exceptions + r.violations for r in self.reports())
        if after > before or self.done >= self.n:
            print(json.dumps(self._summary(), allow_nan=False), flush=True)
            if after > before:
                raise AssertionError(next(f for r in reversed(self.reports()) for f in reversed(r.findings)))
            import os

            os._exit(0)

    def _mavlink(self, mode: int, body: bytes) -> None:
        h = self.mav
        if mode % 3 == 0 or len(body) < 2:
            h.feed(body)
        else:
            cls = h.gen.classes[body[0] % len(h.gen.classes)]
            signer = h._sign_with() if mode % 3 == 2 else None
            h.feed(h.gen.packet(cls, body[1:], signer, source=h.gen.gcs))
        self._fed += 1
        if self._fed % h.per_tick == 0:
            h.tick()

    def _can(self, body: bytes) -> None:
        h = self.can
        i = 0
        frames = 0
        while i + 5 <= len(body) and frames < 64:
            can_id = int.from_bytes(body[i:i + 4], "little") & 0x1FFFFFFF
            n = body[i + 4] % 9
            h._put(can_id, bytes(body[i + 5:i + 5 + n]), h.emu.now_s)
            i += 5 + n
            frames += 1
        h._send_queued(h.emu.now_s, len(h._wire))
        h.report.inputs -= frames - 1  # one libFuzzer input, however many frames
        h.tick()


def _atheris(targets: tuple[str, ...], n_inputs: int, seed: int, corpus: str | None) -> int:
    try:
        import atheris
    except ImportError:
        print("auvemu fuzz: error: --engine atheris needs the atheris package (pip install atheris)", file=sys.stderr)
        return 2
    campaign = _AtherisCampaign(targets, seed, n_inputs)
    atheris.instrument_all()
    args = [sys.argv[0], f"-runs={n_inputs + 1}", f"-seed={seed or 1}", "-rss_limit_mb=4096"]
    if corpus:
        Path(corpus).mkdir(parents=True, exist_ok=True)
        args.append(corpus)
    atheris.Setup(args, campaign.one)
    atheris.Fuzz()
    return 0


def build_parser(parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser) -> argparse.ArgumentParser:
    """`auvemu fuzz`'s options (`parser_class`: the CLI's, with one-line errors)."""
    ap = parser_class(
        allow_abbrev=False,  # --input is not --inputs
        prog="auvemu fuzz",
        usage="auvemu fuzz [options]",
        description="Fuzz the vehicle's inputs in-process, in simulated time: MAVLink bytes, CAN frames, "
                    "configuration, mission and parameter files, and the FTP and log services (three FTP clients "
                    "at once, with their own sessions and retransmissions). Prints a JSON summary.")
    ap.add_argument("--target", choices=(*TARGETS, "all"), default="all",
                    help="what to fuzz (default: all of them)")
    ap.add_argument("--inputs", type=int, default=None, metavar="N",
                    help="inputs per target (default: mavlink 100000, can 100000 frames, files 2000, "
                         "services 50000)")
    ap.add_argument("--seed", type=int, default=0, metavar="S", help="the campaign's seed (default 0)")
    ap.add_argument("--json", action="store_true", help="the summary on one line (default: indented)")
    ap.add_argument("--engine", choices=("random", "atheris"), default="random",
                    help="random: mutation and generation from the seed; atheris: coverage-guided (needs the "
                         "optional atheris package) (default: random)")
    ap.add_argument("--corpus", metavar="DIR", help="atheris: keep the corpus here (default: none)")
    ap.add_argument("--save", metavar="DIR", help="files: write the inputs behind each finding here (default: none)")
    quiet_option(ap)
    return ap


def main(argv: list[str] | None = None, parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser) -> int:
    """`auvemu fuzz`: a long campaign; prints one JSON summary; exit status 0 if nothing was
    found, 1 if something was, 2 for a usage error."""
    ap = build_parser(parser_class)
    args = ap.parse_intermixed_args(argv)
    if args.inputs is not None and args.inputs <= 0:
        ap.error(f"--inputs {args.inputs}: expected a positive number of inputs")
    targets = TARGETS if args.target == "all" else (args.target,)
    if args.engine == "atheris":
        return _atheris(targets, args.inputs or 100_000, args.seed, args.corpus)
    start = time.perf_counter()
    reports: list[Report] = []
    bar = _Progress(sum(args.inputs or DEFAULT_INPUTS[t] for t in targets), args.quiet)
    with bar.bar:
        for t in targets:
            n = args.inputs or DEFAULT_INPUTS[t]
            if t == "mavlink":
                reports += fuzz_mavlink(n, args.seed, bar.hook)
            elif t == "can":
                reports += fuzz_can(n, args.seed, bar.hook)
            elif t == "services":
                reports += fuzz_services(n, args.seed, bar.hook)
            else:
                reports += fuzz_files(n, args.seed, Path(args.save) if args.save else None, bar.hook)
    rep = summary(reports, time.perf_counter() - start)
    print(json.dumps(rep, allow_nan=False, indent=None if args.json else 2))
    return 0 if rep["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
