"""The onboard logs: runs kept in --log-dir, served by the MAVLink log protocol as tar archives.
In lockstep, through a pymavlink ground station that loses packets and asks again, as the guide's
retries do."""

from __future__ import annotations

import io
import json
import os
import random
import tarfile
from pathlib import Path

import pytest

from bridge.files.runs import RunArchive, RunStore, archive_previous, run_numbers
from bridge.harness.emulator import Emulator
from bridge.harness.fixtures import MavClient
from bridge.mavlink.dialect import mavlink as M
from bridge.mavlink.logs import RATE_BYTES_PER_S

# ---- the archive ------------------------------------------------------------------------------------


def _tarfile_bytes(run: Path) -> bytes:
    """What Python's tarfile writes for the run's regular files, as RunArchive describes them."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.USTAR_FORMAT) as tf:
        for name in sorted(p.name for p in run.iterdir() if p.is_file() and not p.is_symlink()):
            st = os.lstat(run / name)
            info = tarfile.TarInfo(name)
            info.size, info.mtime, info.mode = st.st_size, int(st.st_mtime), 0o644
            info.uname = info.gname = ""
            with open(run / name, "rb") as f:
                tf.addfile(info, f)
    return buf.getvalue()


def _make_run(d: Path, sizes: dict[str, int], seed: int = 0) -> Path:
    d.mkdir(parents=True)
    rng = random.Random(seed)
    for name, n in sizes.items():
        (d / name).write_bytes(rng.randbytes(n))
    return d


@pytest.mark.parametrize("sizes", [
    {"run.csv": 0},
    {"run.json": 200, "mavlink.tlog": 511, "run.csv": 512, "can.log": 513},
    {"a": 10240 * 3, "b": 1},
    {"big.bin": 1_000_003},
])
def test_the_archive_is_what_tarfile_writes_and_reads_at_any_offset(tmp_path, sizes):
    run = _make_run(tmp_path / "run-0001", sizes)
    (run / "link").symlink_to("/etc/passwd")  # never an archive member
    (run / "sub").mkdir()
    arch = RunArchive(run)
    expected = _tarfile_bytes(run)
    assert arch.size == len(expected)
    assert arch.read(0, arch.size + 100) == expected
    rng = random.Random(1)
    for _ in range(200):
        ofs = rng.randrange(0, arch.size + 50)
        n = rng.randrange(0, 3000)
        assert arch.read(ofs, n) == expected[ofs:ofs + n]
    with tarfile.open(fileobj=io.BytesIO(expected)) as tf:
        assert sorted(tf.getnames()) == sorted(sizes)


def test_a_file_that_shrinks_keeps_the_archive_layout(tmp_path):
    run = _make_run(tmp_path / "run-0001", {"x": 5000, "y": 100})
    arch = RunArchive(run)
    size = arch.size
    (run / "x").write_bytes(b"short")
    data = arch.read(0, size)
    assert len(data) == size
    with tarfile.open(fileobj=io.BytesIO(data)) as tf:
        assert tf.extractfile("y").read() == (run / "y").read_bytes()
        assert tf.extractfile("x").read()[:5] == b"short"


def test_each_start_moves_the_previous_run_into_the_next_numbered_directory(tmp_path):
    d = tmp_path / "logs"
    d.mkdir()
    assert archive_previous(d) is None
    (d / "run.csv").write_text("one\n")
    (d / "mavlink.tlog").write_bytes(b"\x00" * 10)
    first = archive_previous(d)
    assert first == d / "run-0001" and (first / "run.csv").read_text() == "one\n"
    assert not (d / "run.csv").exists()
    meta = json.loads((first / "run.json").read_text())  # a run from before run.json: dated by its files
    assert meta["started_unix_s"] == pytest.approx((first / "run.csv").stat().st_mtime, abs=1)
    (d / "run-0007").mkdir()
    (d / "run-0008").write_text("a file in the way")
    (d / "run.csv").write_text("two\n")
    (d / "can.log").symlink_to(tmp_path / "elsewhere.log")  # the user's redirection: left alone
    assert archive_previous(d) == d / "run-0009"
    assert (d / "can.log").is_symlink() and not (d / "run-0009" / "can.log").exists()
    assert [n for n, _ in run_numbers(d)] == [1, 7, 9]


def test_the_fast_log_data_frame_is_what_pymavlink_packs():
    from bridge.mavlink.logs import pack_log_data

    rng = random.Random(2)
    ours, theirs = M.MAVLink(None, 1, 1), M.MAVLink(None, 1, 1)
    sent = []
    theirs.file = type("F", (), {"write": lambda self, b: sent.append(bytes(b))})()
    for i in range(600):
        n = rng.choice([0, 1, 45, 89, 90])
        data = rng.randbytes(n) if i % 3 else bytes(n)  # zeros at the end are trimmed in MAVLink 2
        log_id, ofs = rng.randrange(65536), rng.randrange(2**32)
        frame = pack_log_data(ours, log_id, ofs, data)
        theirs.send(M.MAVLink_log_data_message(log_id, ofs, n, list(data.ljust(90, b"\0"))))
        assert frame == sent[-1], i
    assert ours.seq == theirs.seq


# ---- the protocol -----------------------------------------------------------------------------------


def _run_once(log_dir: Path, seconds: float = 2.0) -> None:
    with Emulator(mavlink=[], params_file=None, log_dir=log_dir) as emu:
        emu.step(seconds)


@pytest.fixture
def two_runs(tmp_path):
    """A log directory with two closed runs and a vehicle writing the third."""
    logs = tmp_path / "logs"
    _run_once(logs, 2.0)
    _run_once(logs, 3.0)
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=None, log_dir=logs) as emu:
        c = MavClient(emu)
        c.wait("HEARTBEAT")
        yield emu, c, logs
        c.close()


def list_logs(c: MavClient) -> list:
    c.mark()
    c.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    first = c.wait("LOG_ENTRY")
    n = first.num_logs
    c.wait("LOG_ENTRY", lambda m: False, timeout_s=0.5)  # the rest, a few per tick
    entries = {m.id: m for m in c.messages("LOG_ENTRY")}
    assert n == 0 or len(entries) == n
    return [entries[k] for k in sorted(entries)]


def download(c: MavClient, log_id: int, size: int, loss: float = 0.0, seed: int = 0) -> tuple[bytes, int]:
    """The whole log, as MAVProxy fetches it: everything from 0, then what is missing again, until
    every 90-byte bin is there; packets lost at random on the way in. (bytes, requests sent)."""
    rng = random.Random(seed)
    got: dict[int, bytes] = {}
    requests = 0
    want = set(range(-(-size // 90)))
    ranges = [(0, 0xFFFFFFFF)]
    for _ in range(200):
        for ofs, count in ranges:
            c.mav.log_request_data_send(1, 1, log_id, ofs, count)
            requests += 1
        c.mark()
        c.step(max(0.5, 1.2 * size / RATE_BYTES_PER_S) if requests == 1 else 1.0)
        for m in c.messages("LOG_DATA"):
            if m.id == log_id and m.count and rng.random() >= loss:
                got[m.ofs // 90] = bytes(m.data[:m.count])
        missing = sorted(want - set(got))
        if not missing:
            break
        ranges = []
        start = prev = missing[0]
        for b in missing[1:] + [None]:
            if b is not None and b == prev + 1:
                prev = b
                continue
            ranges.append((start * 90, (prev - start + 1) * 90))
            if b is not None:
                start = prev = b
        ranges = ranges[:20]
    c.mav.log_request_end_send(1, 1)
    return b"".join(got[k] for k in sorted(got)), requests


def test_log_request_list_offers_the_closed_runs_with_true_sizes_and_times(two_runs):
    emu, c, logs = two_runs
    entries = list_logs(c)
    runs = run_numbers(logs)
    assert [n for n, _ in runs] == [1, 2] and (logs / "run.csv").exists()  # the third is at the top, held back
    assert [e.id for e in entries] == [0, 1]  # 0-based, as a generic autopilot's (QGC's LogDownloadController)
    for e, (_, path) in zip(entries, runs):
        assert (e.num_logs, e.last_log_num) == (2, 1)
        assert e.size == len(_tarfile_bytes(path))
        assert e.time_utc == int(json.loads((path / "run.json").read_text())["started_unix_s"])


def test_the_log_ids_are_those_qgroundcontrol_expects_of_the_autopilot_the_heartbeat_names(two_runs):
    """QGC's LogDownloadController::_logEntry fills a list of num_logs entries, indexed by
    `id - offset`, where the offset is 1 for MAV_AUTOPILOT_ARDUPILOTMEGA and 0 for any other
    autopilot; an ID outside the list is dropped and the list never completes. Its rule, applied
    to what the vehicle says it is and what it lists; then its retry of one missing entry."""
    emu, c, logs = two_runs
    autopilot = c.wait("HEARTBEAT").autopilot
    offset = 1 if autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA else 0
    entries = list_logs(c)
    received = [False] * entries[0].num_logs
    for e in entries:
        assert 0 <= e.id - offset < len(received), e
        received[e.id - offset] = True
    assert all(received)
    c.mark()
    c.mav.log_request_list_send(1, 1, 1 + offset, 1 + offset)  # _findMissingEntries: index 1 again
    c.step(0.5)
    assert [m.id - offset for m in c.messages("LOG_ENTRY")] == [1]


def test_a_log_downloads_whole_through_lost_packets_and_matches_the_files(two_runs):
    emu, c, logs = two_runs
    entry = list_logs(c)[1]
    data, requests = download(c, entry.id, entry.size, loss=0.1, seed=3)
    assert requests > 1  # losses were asked for again
    assert data == _tarfile_bytes(logs / "run-0002")
    with tarfile.open(fileobj=io.BytesIO(data)) as tf:
        for name in ("run.json", "run.csv", "mavlink.tlog"):
            assert tf.extractfile(name).read() == (logs / "run-0002" / name).read_bytes()


def test_the_download_is_rate_limited_in_simulated_time(two_runs):
    emu, c, logs = two_runs
    entry = list_logs(c)[0]
    sent = emu.vehicle.logs.bytes_sent
    c.mav.log_request_data_send(1, 1, entry.id, 0, 0xFFFFFFFF)
    c.step(0.5)
    rate = (emu.vehicle.logs.bytes_sent - sent) / 0.5
    # at most the rate, LOG_DATA's framing counted, plus the two ticks' credit an idle link holds
    assert 0.5 * RATE_BYTES_PER_S < rate <= (RATE_BYTES_PER_S * (0.5 + 2 / 50)) * 90 / 110 / 0.5
    c.mav.log_request_end_send(1, 1)
    c.step(0.1)
    sent = emu.vehicle.logs.bytes_sent
    c.step(0.5)
    assert emu.vehicle.logs.bytes_sent == sent  # LOG_REQUEST_END stops it


def test_a_log_that_is_not_there_and_an_offset_past_the_end_get_an_empty_log_data(two_runs):
    emu, c, logs = two_runs
    entry = list_logs(c)[0]
    c.mark()
    c.mav.log_request_data_send(1, 1, 9, 0, 1000)
    m = c.wait("LOG_DATA")
    assert (m.id, m.count) == (9, 0)
    assert any("no log 9" in t and "0..1" in t for t in c.texts())
    c.mark()
    c.mav.log_request_data_send(1, 1, entry.id, entry.size + 5, 90)
    m = c.wait("LOG_DATA")
    assert (m.id, m.ofs, m.count) == (entry.id, entry.size + 5, 0)
    assert emu.vehicle.refused()["logs"] == 1


def test_log_erase_removes_the_closed_runs_and_never_the_one_being_written(two_runs):
    emu, c, logs = two_runs
    before = {p.name: p.read_bytes() for p in logs.iterdir() if p.is_file()}
    c.mark()
    c.mav.log_erase_send(1, 1)
    c.step(0.2)
    assert run_numbers(logs) == []
    assert any(t.startswith("Logs erased: 2 runs") for t in c.texts())
    c.step(1.0)
    assert set(before) <= {p.name for p in logs.iterdir()}  # the current run's files are all still there
    assert (logs / "run.json").read_bytes() == before["run.json"]
    entries = list_logs(c)
    assert len(entries) == 1 and (entries[0].id, entries[0].num_logs) == (0, 0)


def test_without_logs_the_list_is_the_one_empty_entry(mav_client):
    entries = list_logs(mav_client)
    assert len(entries) == 1 and (entries[0].id, entries[0].num_logs, entries[0].size) == (0, 0, 0)


def test_run_store_never_lists_a_symlinked_run(tmp_path):
    logs = tmp_path / "logs"
    _make_run(logs / "run-0001", {"run.csv": 10})
    _make_run(tmp_path / "outside", {"secret": 10})
    (logs / "run-0002").symlink_to(tmp_path / "outside")
    store = RunStore(logs)
    assert [e.path.name for e in store.entries()] == ["run-0001"]
    assert store.erase() == (1, [])
    assert (tmp_path / "outside" / "secret").exists()
