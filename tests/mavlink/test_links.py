"""Connection strings: every malformed one refused in one line saying what was given and the forms
accepted (never a Python exception's text), through `open_link` and through `auvemu run`; the
label names where the string came from. Loopback only, free ports."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from bridge.mavlink.links import FORMS, LinkError, open_link

NOT_A_STRING = "expected a pymavlink connection string: " + FORMS


def host_port(scheme: str) -> str:
    port = 5760 if scheme.startswith("tcp") else 14550
    return f"expected HOST:PORT after {scheme}:, PORT 0 to 65535, e.g. {scheme}:127.0.0.1:{port}"


BAD = [
    ("bogus:xyz", f"--mavlink bogus:xyz: {NOT_A_STRING}"),
    ("serial:", "--mavlink serial:: expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyUSB0:57600"),
    ("serial:/dev/ttyUSB0", "--mavlink serial:/dev/ttyUSB0: expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyUSB0:57600"),
    ("/dev/ttyUSB0:fast", "--mavlink /dev/ttyUSB0:fast: baud rate 'fast': expected a positive integer, e.g. "
                          "/dev/ttyUSB0:57600 (a telemetry radio) or /dev/ttyUSB0:921600 (a companion computer)"),
    ("serial:/dev/auvemu-no-such-port:57600",
     "--mavlink serial:/dev/auvemu-no-such-port:57600: cannot open /dev/auvemu-no-such-port: No such file or directory"),
    ("/dev/auvemu-no-such-port,115200",
     "--mavlink /dev/auvemu-no-such-port,115200: cannot open /dev/auvemu-no-such-port: No such file or directory"),
    ("", f"--mavlink '': {NOT_A_STRING}"),
    ("nowhere", f"--mavlink nowhere: {NOT_A_STRING}"),
    ("udpout:", f"--mavlink udpout:: {host_port('udpout')}"),
    ("udpout:127.0.0.1", f"--mavlink udpout:127.0.0.1: {host_port('udpout')}"),
    ("tcpin:host:abc", f"--mavlink tcpin:host:abc: {host_port('tcpin')}"),
    ("udpout:127.0.0.1:-5", f"--mavlink udpout:127.0.0.1:-5: {host_port('udpout')}"),
    ("tcpin:127.0.0.1:99999", f"--mavlink tcpin:127.0.0.1:99999: {host_port('tcpin')}"),
    ("tcp:127.0.0.1:abc", f"--mavlink tcp:127.0.0.1:abc: {host_port('tcp')}"),
    ("udpin:[::1:5", f"--mavlink udpin:[::1:5: {host_port('udpin')}"),
    ("udpout:a b:5", f"--mavlink 'udpout:a b:5': {host_port('udpout')}"),
    ("udpout:127.0.0.1:\u0663", f"--mavlink udpout:127.0.0.1:\u0663: {host_port('udpout')}"),  # an Arabic-Indic 3
    ("udpout:x.invalid:5", "--mavlink udpout:x.invalid:5: cannot resolve x.invalid: {resolver}"),  # RFC 6761
    ("tcp:[::1]:5760", "--mavlink tcp:[::1]:5760: expected an IPv4 address or a host name (pymavlink's TCP "
                       "client takes no IPv6 address), e.g. tcp:127.0.0.1:5760"),
]


def resolver_says(host: str) -> str:
    """What this machine's resolver says of a name that cannot resolve (it differs offline)."""
    try:
        socket.getaddrinfo(host, 5, type=socket.SOCK_DGRAM)
    except socket.gaierror as e:
        return e.strerror
    pytest.skip(f"{host} resolves here")


@pytest.mark.parametrize("url, message", BAD)
def test_a_malformed_connection_string_is_refused_in_one_line(url, message):
    if "{resolver}" in message:
        message = message.format(resolver=resolver_says("x.invalid"))
    with pytest.raises(LinkError) as info:
        open_link(url, 1, 1)
    assert str(info.value) == message


@pytest.mark.parametrize("url, message", [b for b in BAD if b[0] in (
    "bogus:xyz", "udpout:", "udpout:127.0.0.1", "tcpin:host:abc", "udpout:127.0.0.1:-5", "serial:")] + [
    ("", "run: --mavlink '': an empty value; expected URL (leave the option out for its default); usage: auvemu run "
         "[options] (auvemu run --help says more)")])  # an empty value: refused by the parser, as any option's
def test_auvemu_run_refuses_a_malformed_mavlink_in_one_line_exit_2(url, message, tmp_path):
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", "--mavlink", url, "--duration", "1",
                        "--lockstep", "--params", "none", "--mission-store", "none"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert (r.returncode, r.stderr) == (2, f"auvemu: error: {message}\n")
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("url, device, baud", [
    ("serial:/dev/ttyUSB0:57600", "/dev/ttyUSB0", 57600), ("/dev/ttyUSB0:57600", "/dev/ttyUSB0", 57600),
    ("/dev/ttyACM1,921600", "/dev/ttyACM1", 921600), ("COM3:57600", "COM3", 57600),
    ("serial:/tmp/ttyV0:115200", "/tmp/ttyV0", 115200),  # after serial:, any path (a socat pty, say)
])
def test_serial_connection_strings_name_the_device_and_its_baud_rate(monkeypatch, url, device, baud):
    import serial

    from bridge.mavlink import links

    opened = []

    class FakePort:
        def __init__(self, port, baudrate, timeout, write_timeout):
            opened.append((port, baudrate, timeout, write_timeout))

        def fileno(self):
            return -1

        def close(self):
            pass

    monkeypatch.setattr(serial, "Serial", FakePort)
    link = links.open_link(url, 1, 1)
    assert isinstance(link, links.SerialLink) and opened == [(device, baud, 0, 0)]  # never blocking
    link.close()


def test_the_label_names_where_the_string_came_from():
    with pytest.raises(LinkError) as info:
        open_link("nowhere", 1, 1, "f.yaml: ground_station: 'nowhere'")
    assert str(info.value) == f"f.yaml: ground_station: 'nowhere': {NOT_A_STRING}"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        busy = s.getsockname()[1]
        with pytest.raises(LinkError) as info:
            open_link(f"tcpin:127.0.0.1:{busy}", 1, 1, "here")
    assert str(info.value) == f"here: cannot listen on 127.0.0.1:{busy}: Address already in use"


def test_udpout_to_a_host_name_resolves_it_once_and_sends_there(monkeypatch):
    real, asked = socket.getaddrinfo, []

    def getaddrinfo(host, port, *args, **kwargs):  # counted; IPv4, as the sink listens
        asked.append(host)
        return real(host, port, socket.AF_INET, socket.SOCK_DGRAM)

    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        sink.settimeout(5)
        port = sink.getsockname()[1]
        link = open_link(f"udpout:localhost:{port}", 1, 1)
        try:
            assert link._peers == [("127.0.0.1", port)]  # an address: no name for sendto to look up
            for _ in range(3):
                link.channels[0].write(b"hello")
                assert sink.recvfrom(16)[0] == b"hello"
            assert link.counters.write_drops == 0 and link.counters.bytes_out == 15
        finally:
            link.close()
    assert asked == ["localhost"]  # at the start, never at a send of the loop


def test_udpbcast_may_send_to_a_broadcast_address():
    link = open_link("udpbcast:127.255.255.255:9", 1, 1)
    try:
        assert link.sock.getsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST) == 1
        link.channels[0].write(b"x")
        assert link.counters.write_drops == 0
    finally:
        link.close()


def test_udpout_takes_a_bracketed_ipv6_address():
    if not socket.has_ipv6:
        pytest.skip("no IPv6")
    try:
        sink = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        sink.bind(("::1", 0))
    except OSError:
        pytest.skip("no IPv6 loopback")
    with sink:
        sink.settimeout(5)
        link = open_link(f"udpout:[::1]:{sink.getsockname()[1]}", 1, 1)
        try:
            link.channels[0].write(b"six")
            assert sink.recvfrom(16)[0] == b"six"
        finally:
            link.close()
