"""What the real-client tests share: `auvemu run` as a subprocess, MAVProxy's console over
pipes, MAVSDK callbacks collected for waiting. These clients keep wall-clock time-outs, so here,
and only here, waits have wall-clock deadlines; each waits on an event (a line printed, a message
received), never on a fixed sleep."""

from __future__ import annotations

import queue
import re
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Vehicle:
    """`auvemu run` in a subprocess (logs, parameters and missions in `tmp_path`); ready once it
    has printed where it listens. Its output is drained all along, so a full pipe never blocks it."""

    def __init__(self, tmp_path: Path, *args: str, speedup: float = 4.0, duration: float = 120.0,
                 config_text: str | None = None, ready: str = "auvemu: vehicle", params: str = "vehicle.parm",
                 store: str = "mission.plan") -> None:
        """`ready`: the line that says it listens (a fleet prints its vehicles first: `auvemu: fleet`);
        the lines before it are in `banner`. `params`, `store`: file names in tmp_path (a fleet's
        hold {sysid})."""
        self.log_dir = tmp_path / "logs"
        self.params = tmp_path / params
        self.store = tmp_path / store
        self.banner: list[str] = []
        extra = list(args)
        if config_text is not None:
            cfg = tmp_path / "vehicle.yaml"
            cfg.write_text(config_text)
            extra = ["--config", str(cfg), *extra]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bridge.cli", "run", "--speedup", str(speedup), "--duration", str(duration),
             "--params", str(self.params), "--mission-store", str(self.store), "--log-dir", str(self.log_dir),
             *extra],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + 30
        try:
            while time.monotonic() < deadline:
                if sel.select(timeout=1.0):
                    line = self.proc.stdout.readline()
                    self.banner.append(line)
                    if line.startswith(ready):
                        break
                    assert line, "auvemu run exited before it was ready: " + "".join(self.banner[-20:])
            else:
                raise AssertionError("auvemu run did not start")
        finally:
            sel.close()
        self.output: list[str] = []
        self._printed = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self._printed:
                self.output.append(line)
                self._printed.notify_all()

    def expect(self, text: str, timeout: float = 30.0) -> None:
        """Wait until the vehicle has printed a line holding `text`."""
        with self._printed:
            assert self._printed.wait_for(lambda: any(text in line for line in self.output), timeout), \
                f"auvemu run never printed {text!r}; it printed:\n" + "".join(self.output[-40:])

    def stop(self) -> str:
        """SIGTERM: the vehicle stops cleanly, flushes its logs; its output."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=60)
        self._reader.join(timeout=10)
        out = "".join(self.output)
        assert self.proc.returncode == 0, out[-3000:]
        return out

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


class Console:
    """MAVProxy's interactive console over pipes; waits read its output."""

    def __init__(self, master: str, *args: str, cwd: Path | None = None) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "MAVProxy.mavproxy", "--master", master, *args],
                                     cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect_re(self, pattern: str, timeout: float = 30.0) -> re.Match:
        """The first line from now on that matches the regular expression `pattern`."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.5)
            except queue.Empty:
                continue
            self.seen.append(line)
            found = re.search(pattern, line)
            if found:
                return found
        raise AssertionError(f"MAVProxy never printed {pattern!r}; it printed:\n" + "\n".join(self.seen[-40:]))

    def expect(self, text: str, timeout: float = 30.0) -> str:
        """The first line from now on that contains `text`."""
        return self.expect_re(re.escape(text), timeout).string

    def printed(self) -> list[str]:
        """Every line MAVProxy has printed so far, those no wait has looked at yet included."""
        while True:
            try:
                self.seen.append(self.lines.get_nowait())
            except queue.Empty:
                return self.seen

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()  # EOF: MAVProxy exits cleanly and closes its tlog
                self.proc.wait(timeout=20)
            except (subprocess.TimeoutExpired, BrokenPipeError):
                self.proc.kill()
                self.proc.wait(timeout=10)


class Inbox:
    """Values a client's callbacks deliver from its own threads; `wait` until one is there."""

    def __init__(self) -> None:
        self.items: list = []
        self._cond = threading.Condition()

    def append(self, item) -> None:
        with self._cond:
            self.items.append(item)
            self._cond.notify_all()

    def wait(self, predicate, timeout: float, what: str) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: predicate(self.items), timeout), f"timed out waiting for {what}"

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]

    def __iter__(self):
        return iter(list(self.items))


class PtyWire:
    """Pseudo-terminals joined as one wire, for programs that open a serial port by its path:
    what one writes to its port, every other reads from its own, nothing comes back to the
    writer (a null-modem cable for two; for `slcan=True`, a CAN bus of slcan adapters: whole
    lines, only the frames ('T', 't', 'R', 'r'), as each adapter puts on the bus what it is told
    to send; its own commands, O, C, S8, are the adapter's, ACKed with a CR as an adapter does).
    Each port is in raw mode from the start, as a UART is. What a reader has not taken yet waits
    for it, as a USB adapter's flow control keeps it, never cut in the middle of a line. A thread
    carries the bytes; `close()` stops it."""

    FRAMES = tuple(b"TtRr")

    def __init__(self, ports: int = 2, slcan: bool = False) -> None:
        import os
        import tty

        self._os = os
        self.slcan = slcan
        self._pairs = [os.openpty() for _ in range(ports)]
        for master, slave in self._pairs:
            tty.setraw(slave)  # no line discipline: no echo, no waiting for a newline
            os.set_blocking(master, False)
        self.paths = [os.ttyname(slave) for _, slave in self._pairs]
        self.carried = [0] * ports  # bytes (or slcan frames) that came from each port
        self._partial = [b""] * ports
        self._out = [bytearray() for _ in range(ports)]  # waiting for each port's reader
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _take(self, i: int, data: bytes) -> None:
        """What port i wrote: onto the others' queues (an slcan line whole, or ACKed back)."""
        if self.slcan:
            lines = (self._partial[i] + data).split(b"\r")
            self._partial[i] = lines.pop()
            frames = [line for line in lines if line and line[0] in self.FRAMES]
            self.carried[i] += len(frames)
            self._out[i] += b"\r" * (len(lines) - len(frames))  # the adapter's own commands, ACKed
            data = b"".join(line + b"\r" for line in frames)
        else:
            self.carried[i] += len(data)
        for j, out in enumerate(self._out):
            if j != i:
                out += data

    def _run(self) -> None:
        import select

        os = self._os
        masters = [m for m, _ in self._pairs]
        while not self._stop.is_set():
            pending = [m for m, out in zip(masters, self._out) if out]
            readable, writable, _ = select.select(masters, pending, [], 0.05)
            for fd in readable:
                try:
                    data = os.read(fd, 65536)
                except OSError:  # nothing after all, or no one has the port open at the moment
                    continue
                self._take(masters.index(fd), data)
            for fd in writable:
                out = self._out[masters.index(fd)]
                try:
                    del out[:os.write(fd, out)]
                except OSError:
                    pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for m, s in self._pairs:
            self._os.close(m)
            self._os.close(s)
