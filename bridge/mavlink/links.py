"""MAVLink transports: the vehicle's endpoints, non-blocking, never stalling the loop.

A *link* is one endpoint given by a pymavlink connection string. It has one or more *channels*:
the conversations with individual peers, each with its own MAVLink parser, sequence numbers and
signing state. `tcpin:HOST:PORT` is a real multi-client server (pymavlink's own serves one client
and misses disconnects); `udpout:`/`udpbcast:` and `udpin:`/`udp:` are plain datagram sockets; a
`tcp:` client goes through `pymavlink.mavutil`; `serial:DEVICE:BAUD`, or `DEVICE:BAUD` as pymavlink
writes a serial port (`/dev/ttyUSB0:57600`, `COM3:57600`), is a telemetry radio or a companion
computer's UART, through pyserial (the `serial` extra), read and written without blocking. Every
other string is refused, in one line naming the forms accepted (`FORMS`).

Writes never block: a peer that cannot keep up (a full TCP send buffer in a sped-up run) loses
what does not fit, and the drop is counted.
"""

from __future__ import annotations

import contextlib
import errno
import io
import hashlib
import hmac
import os
import re
import socket
from dataclasses import dataclass
from typing import Callable

from bridge.files.text import one_line, show
from bridge.mavlink.dialect import mavlink

MAX_DATAGRAM = 65535
TCP_READ = 65536


class LinkError(ValueError):
    """A connection string that cannot be opened; one line for the user."""


@dataclass
class LinkCounters:
    bytes_in: int = 0
    bytes_out: int = 0
    write_drops: int = 0  # writes lost to a full buffer or a dead peer


class _MAVLink(mavlink.MAVLink):
    """pymavlink's parser, with the signature checked before a signing stream's timestamp moves.

    pymavlink 2.4.50's `check_signature` records the packet's timestamp for its stream (link ID,
    system, component) *before* it verifies the signature, so one forged packet with a far-future
    timestamp, sent as a ground station's stream, makes the vehicle refuse every genuine packet of
    that stream afterwards as a replay. Here a packet whose signature is wrong never reaches that
    bookkeeping; a genuine one goes through pymavlink's own checks (timestamps, replays) unchanged.
    """

    def check_signature(self, msgbuf, srcSystem: int, srcComponent: int) -> bool:
        digest = hashlib.sha256(self.signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False
        return super().check_signature(msgbuf, srcSystem, srcComponent)


class Channel:
    """One peer conversation: parse its bytes, write ours."""

    def __init__(self, link: "Link", name: str, write: Callable[[bytes], None], sysid: int, compid: int) -> None:
        self.link = link
        self.name = name
        self._write = write
        self.mav = _MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.closed = False
        self.v1_peer = False  # all the peer has sent is MAVLink 1: answer in MAVLink 1
        self.v2_heard = False

    def heard(self, msg) -> None:
        """Note the protocol version of a packet the peer sent (the guide's version negotiation)."""
        if self.v2_heard:
            return
        buf = msg.get_msgbuf() if msg.get_type() != "BAD_DATA" else None
        if not buf:
            return
        if buf[0] == 0xFD:
            self.v2_heard = True
            self.v1_peer = False
        elif buf[0] == 0xFE:
            self.v1_peer = True

    def write(self, data: bytes) -> None:  # the file interface pymavlink's MAVLink object writes to
        if not self.closed:
            self._write(data)

    def parse(self, data: bytes) -> list:
        try:
            return self.mav.parse_buffer(data) or []
        except mavlink.MAVError:  # robust parsing reports bad data as messages; keep this path safe too
            return []


FORMS = ("tcpin:HOST:PORT (a server), tcp:HOST:PORT (a client), udpin:HOST:PORT or udp:HOST:PORT (listen), "
         "udpout:HOST:PORT or udpbcast:HOST:PORT (send), PORT 0 to 65535; serial:DEVICE:BAUD or DEVICE:BAUD "
         "(a serial port, e.g. /dev/ttyUSB0:57600)")
# pymavlink's way of naming a serial port: a device path (or a Windows COM port) and its baud rate
_SERIAL = re.compile(r"(?P<device>(?:/dev/|COM\d).*?)[:,](?P<baud>[^:,]*)$", re.IGNORECASE)
_SERIAL_ANY = re.compile(r"(?P<device>.+)[:,](?P<baud>[^:,]*)$")  # after serial:, any device path
_SCHEMES = ("tcpin", "tcp", "udpin", "udp", "udpout", "udpbcast")


def _where(url: str, where: str | None) -> str:
    """How a message names the endpoint: `--mavlink URL`, or the caller's own words (a file and key)."""
    if where is not None:
        return where
    return f"--mavlink {url if url and url.isprintable() and ' ' not in url else show(url)}"


def _split_host_port(spec: str, url: str, where: str | None = None) -> tuple[str, int]:
    """HOST:PORT (HOST a name, an IPv4 address or a bracketed IPv6 one; empty: 127.0.0.1)."""
    scheme = url.partition(":")[0]
    host, sep, port = spec.rpartition(":")
    ok = sep and port.isascii() and port.isdigit() and int(port) <= 65535
    if ok and host.startswith("["):
        ok = host.endswith("]") and ":" in host
        host = host[1:-1]
    elif ok:
        ok = host.isprintable() and not any(c in host for c in "[] /")
    if not ok:
        example = "5760" if scheme.startswith("tcp") else "14550"
        raise LinkError(f"{_where(url, where)}: expected HOST:PORT after {scheme}:, PORT 0 to 65535, "
                        f"e.g. {scheme}:127.0.0.1:{example}")
    return (host or "127.0.0.1"), int(port)


def _family(host: str) -> int:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


class Link:
    """Base: a named endpoint holding channels."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.counters = LinkCounters()
        self.channels: list[Channel] = []

    def poll(self) -> list[tuple[Channel, bytes]]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def set_ids(self, sysid: int, compid: int) -> None:
        """Send as (sysid, compid) from now on (a reboot with another MAV_SYS_ID or MAV_COMP_ID)."""
        for ch in self.channels:
            ch.mav.srcSystem, ch.mav.srcComponent = sysid, compid

    @property
    def address(self) -> str:
        """A pymavlink connection string a client uses to reach this endpoint."""
        return self.url

    @property
    def endpoint(self) -> str:
        """The endpoint as `--mavlink` names it (the vehicle's side), with the port it really has."""
        return self.url


def _hostport(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


class TcpServerLink(Link):
    """`tcpin:HOST:PORT`: accepts any number of clients; each is a channel."""

    def __init__(self, url: str, host: str, port: int, sysid: int, compid: int, where: str | None = None) -> None:
        super().__init__(url)
        self._ids = (sysid, compid)
        self.sock = socket.socket(_family(host), socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise LinkError(f"{_where(url, where)}: cannot listen on {host}:{port}: {e.strerror}") from None
        self.sock.listen(8)
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self._clients: dict[Channel, socket.socket] = {}

    @property
    def address(self) -> str:
        return f"tcp:{_hostport(self.sock.getsockname()[0], self.port)}"

    @property
    def endpoint(self) -> str:
        return f"tcpin:{_hostport(self.sock.getsockname()[0], self.port)}"

    def set_ids(self, sysid: int, compid: int) -> None:
        self._ids = (sysid, compid)  # for the clients still to come
        super().set_ids(sysid, compid)

    def _accept(self) -> None:
        while True:
            try:
                conn, peer = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            ch = Channel(self, f"tcp {peer[0]}:{peer[1]}", lambda data, c=conn: self._send(c, data), *self._ids)
            self._clients[ch] = conn
            self.channels.append(ch)

    def _send(self, conn: socket.socket, data: bytes) -> None:
        try:
            n = conn.send(data)
            self.counters.bytes_out += n
            if n < len(data):
                self.counters.write_drops += 1
        except (BlockingIOError, InterruptedError):
            self.counters.write_drops += 1
        except OSError:
            self.counters.write_drops += 1
            for ch, c in list(self._clients.items()):
                if c is conn:
                    self._drop(ch)

    def _drop(self, ch: Channel) -> None:
        conn = self._clients.pop(ch, None)
        ch.closed = True
        if ch in self.channels:
            self.channels.remove(ch)
        if conn is not None:
            conn.close()

    def poll(self) -> list[tuple[Channel, bytes]]:
        self._accept()
        out = []
        for ch, conn in list(self._clients.items()):
            try:
                data = conn.recv(TCP_READ)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                self._drop(ch)
                continue
            if not data:  # the peer closed the connection
                self._drop(ch)
                continue
            self.counters.bytes_in += len(data)
            out.append((ch, data))
        return out

    def close(self) -> None:
        for ch in list(self._clients):
            self._drop(ch)
        self.sock.close()


class UdpLink(Link):
    """`udpout:HOST:PORT` sends to a fixed peer; `udpin:`/`udp:` binds and answers whoever spoke."""

    def __init__(self, url: str, host: str, port: int, sysid: int, compid: int, listen: bool,
                 where: str | None = None, broadcast: bool = False) -> None:
        super().__init__(url)
        family = _family(host)
        if not listen:  # the peer's name resolved once, here, not at every send of the loop
            try:
                family, _, _, _, peer = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
            except OSError as e:
                raise LinkError(f"{_where(url, where)}: cannot resolve {host}: {e.strerror}") from None
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        if broadcast:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        self.listen = listen
        if listen:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self.sock.bind((host, port))
            except OSError as e:
                self.sock.close()
                raise LinkError(f"{_where(url, where)}: cannot bind {host}:{port}: {e.strerror}") from None
            self._peers: list = []
        else:
            self._peers = [peer]
        self.sock.setblocking(False)
        self.channels.append(Channel(self, url, self._send, sysid, compid))

    @property
    def address(self) -> str:
        if self.listen:  # a client sends here
            return f"udpout:{_hostport(*self.sock.getsockname()[:2])}"
        return self.url

    @property
    def endpoint(self) -> str:
        if self.listen:
            return f"{self.url.partition(':')[0]}:{_hostport(*self.sock.getsockname()[:2])}"
        return self.url

    def _send(self, data: bytes) -> None:
        for peer in self._peers:
            try:
                self.sock.sendto(data, peer)
                self.counters.bytes_out += len(data)
            except (BlockingIOError, InterruptedError):
                self.counters.write_drops += 1
            except OSError as e:
                # ECONNREFUSED: nobody listens there yet (QGC not started); that is normal
                if e.errno != errno.ECONNREFUSED:
                    self.counters.write_drops += 1

    def poll(self) -> list[tuple[Channel, bytes]]:
        out = []
        ch = self.channels[0]
        while True:
            try:
                data, peer = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            self.counters.bytes_in += len(data)
            if self.listen and peer not in self._peers:
                self._peers.append(peer)
            out.append((ch, data))
        return out

    def close(self) -> None:
        self.sock.close()


class MavutilLink(Link):
    """Any other pymavlink connection string (serial ports, `tcp:` clients), through mavutil."""

    def __init__(self, url: str, sysid: int, compid: int, where: str | None = None) -> None:
        super().__init__(url)
        from pymavlink import mavutil

        try:
            with contextlib.redirect_stdout(io.StringIO()):  # mavutil prints "[Errno 111] ... sleeping" as it retries
                self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid,
                                                       dialect="all", autoreconnect=True)
        except Exception as e:  # mavutil raises many kinds for a bad device or host
            why = e.strerror if isinstance(e, OSError) and e.strerror else one_line(str(e) or type(e).__name__)
            raise LinkError(f"{_where(url, where)}: cannot open: {why}") from None
        self.channels.append(Channel(self, url, self._send, sysid, compid))

    def _send(self, data: bytes) -> None:
        try:
            self.conn.write(data)
            self.counters.bytes_out += len(data)
        except OSError:
            self.counters.write_drops += 1

    def poll(self) -> list[tuple[Channel, bytes]]:
        try:
            data = self.conn.recv(TCP_READ)
        except OSError:
            return []
        if not data:
            return []
        if isinstance(data, str):
            data = data.encode("latin-1")
        self.counters.bytes_in += len(data)
        return [(self.channels[0], bytes(data))]

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass


class SerialLink(Link):
    """`serial:DEVICE:BAUD` (or pymavlink's `DEVICE:BAUD`): one peer at the other end of the wire,
    read and written without blocking; what the port cannot take now (a radio slower than the
    telemetry) is dropped and counted, as a full TCP buffer's is."""

    def __init__(self, url: str, device: str, baud: int, sysid: int, compid: int, where: str | None = None) -> None:
        super().__init__(url)
        try:
            import serial
        except ImportError:
            raise LinkError(f"{_where(url, where)}: a serial port needs pyserial: "
                            "pip install 'auvemu[serial]'") from None
        try:
            self.port = serial.Serial(device, baudrate=baud, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError, ValueError) as e:
            errno_ = getattr(e, "errno", None)  # pyserial wraps the OSError: its text repeats the device
            why = os.strerror(errno_) if errno_ else one_line(str(e) or type(e).__name__)
            raise LinkError(f"{_where(url, where)}: cannot open {device}: {why}") from None
        self.device = device
        self.error: str | None = None  # why the port stopped working (unplugged), if it did
        self._fd = self.port.fileno() if os.name == "posix" else None
        self.channels.append(Channel(self, url, self._send, sysid, compid))

    def _send(self, data: bytes) -> None:
        if self.error:
            return
        try:
            # the descriptor directly on POSIX: pyserial's write retries EAGAIN on a non-blocking port
            n = os.write(self._fd, data) if self._fd is not None else self.port.write(data)
        except BlockingIOError:
            n = 0
        except OSError as e:  # the device went away
            self.error = e.strerror or str(e)
            n = 0
        self.counters.bytes_out += n or 0
        if (n or 0) < len(data):
            self.counters.write_drops += 1

    def poll(self) -> list[tuple[Channel, bytes]]:
        if self.error:
            return []
        try:
            data = self.port.read(TCP_READ)
        except OSError as e:  # pyserial's SerialException is one: the device went away
            self.error = getattr(e, "strerror", None) or one_line(str(e))
            return []
        if not data:
            return []
        self.counters.bytes_in += len(data)
        return [(self.channels[0], bytes(data))]

    def close(self) -> None:
        try:
            self.port.close()
        except OSError:
            pass


def _serial(url: str, where: str | None) -> tuple[str, int] | None:
    """(device, baud) for a serial connection string, None for any other; LinkError for a bad baud rate."""
    body = url[len("serial:"):] if url.lower().startswith("serial:") else url
    found = (_SERIAL_ANY if body is not url else _SERIAL).match(body)
    if found is None:
        if body is not url:
            raise LinkError(f"{_where(url, where)}: expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyUSB0:57600")
        return None
    device, baud = found.group("device", "baud")
    if not (baud.isascii() and baud.isdigit() and 0 < int(baud) <= 20_000_000):
        raise LinkError(f"{_where(url, where)}: baud rate {baud!r}: expected a positive integer, e.g. "
                        f"{device}:57600 (a telemetry radio) or {device}:921600 (a companion computer)")
    return device, int(baud)


def open_link(url: str, sysid: int, compid: int, where: str | None = None) -> Link:
    """Open one endpoint. `where` names it in a LinkError's message (default `--mavlink URL`):
    a fleet file's key, say, so that a bad value is blamed on what gave it."""
    serial_port = _serial(url, where)
    if serial_port is not None:
        return SerialLink(url, *serial_port, sysid, compid, where)
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in _SCHEMES:
        raise LinkError(f"{_where(url, where)}: expected a pymavlink connection string: {FORMS}")
    host, port = _split_host_port(rest, url, where)
    if port == 0 and scheme in ("udpout", "udpbcast", "tcp"):
        raise LinkError(f"{_where(url, where)}: port 0 names no peer; {scheme}: sends to (or connects to) a port, "
                        f"expected 1 to 65535 (port 0, any free port, is for the endpoints that listen: tcpin:, udpin:)")
    if scheme == "tcpin":
        return TcpServerLink(url, host, port, sysid, compid, where)
    if scheme in ("udpout", "udpbcast"):
        return UdpLink(url, host, port, sysid, compid, listen=False, where=where, broadcast=scheme == "udpbcast")
    if scheme in ("udpin", "udp"):
        return UdpLink(url, host, port, sysid, compid, listen=True, where=where)
    if ":" in host:
        raise LinkError(f"{_where(url, where)}: expected an IPv4 address or a host name (pymavlink's TCP client "
                        "takes no IPv6 address), e.g. tcp:127.0.0.1:5760")
    return MavutilLink(f"tcp:{host}:{port}", sysid, compid, where)
