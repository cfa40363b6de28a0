"""Where a link's bytes go: one class per transport, as pymavlink's ``mavutil`` has one per kind
of connection (``mavtcpin``, ``mavtcp``, ``mavudp``, ``mavserial``).

An endpoint is a frozen value (what the configuration names) that opens its own socket, so a
link holds an endpoint and never asks which transport it is:

- :class:`TcpListen` (the world's end by default): a listening socket; :meth:`Endpoint.accept`
  takes a controller's connection;
- :class:`TcpConnect` (the controller's end by default): a connection to the world;
- :class:`Udp`: a socket bound to the address (the world's end, ``bind=True``) or connected to it
  (the controller's); its bytes come in datagrams of whole frames;
- :class:`SerialEndpoint` (``serial:DEVICE:BAUD``, hardware in the loop): a serial line, a byte
  stream like a TCP connection that exists from the start (:mod:`heliform.link.serial_port`).

Every socket an endpoint opens is non-blocking (TCP with ``TCP_NODELAY``).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from typing import Any, ClassVar

__all__ = [
    "Endpoint",
    "SerialEndpoint",
    "TcpConnect",
    "TcpListen",
    "Udp",
    "connect_endpoint",
    "listen_endpoint",
    "parse_endpoint",
    "parse_serial_endpoint",
]

#: UART character on the wire: start bit, 8 data bits, stop bit.
BITS_PER_BYTE = 10


class Endpoint:
    """One end of a link's transport (see the module docstring); subclasses are frozen dataclasses.

    Attributes
    ----------
    kind : str
        ``"tcp"``, ``"udp"`` or ``"serial"`` (for messages).
    datagram : bool
        Bytes arrive in datagrams of whole frames, from any sender (UDP); else a byte stream.
    has_connection : bool
        The transport tells whether the peer is there (TCP): no HEARTBEAT needs repeating.
    shareable : bool
        The controllers of one process may share one connection of this kind (TCP).
    """

    kind: ClassVar[str] = ""
    datagram: ClassVar[bool] = False
    has_connection: ClassVar[bool] = False
    shareable: ClassVar[bool] = False

    def open(self) -> Any:
        """Open the endpoint's socket (or serial port), non-blocking; raises OSError."""
        raise NotImplementedError

    def serve(self) -> tuple[Any, Any]:
        """Open the endpoint for the world's end: ``(listener, connection)``, one of them None.

        A listener's connections come from :meth:`accept`; every other kind is its own connection."""
        return None, self.open()

    def accept(self, listener: socket.socket) -> tuple[socket.socket, str] | None:
        """A connection waiting on ``listener`` and who it is from (``"host:port"``); None: none yet."""
        return None

    def send_all(self, sock: Any, data: bytes) -> None:
        """Write ``data`` whole on an open socket of this endpoint (the controller's end); raises OSError
        (``BlockingIOError``: the peer does not read)."""
        sock.sendall(data)

    def opening(self) -> str:
        """What opening it does, for messages (``"connect to tcp://HOST:PORT"``)."""
        return f"connect to {self}"


@dataclass(frozen=True)
class _Address(Endpoint):
    """An endpoint with an IP address."""

    host: str
    port: int

    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)``."""
        return self.host, self.port

    def _family(self) -> int:
        return socket.AF_INET6 if ":" in self.host else socket.AF_INET

    def __str__(self) -> str:
        return f"{self.kind}://{self.host}:{self.port}"


@dataclass(frozen=True)
class TcpListen(_Address):
    """Listen on ``host:port`` for TCP connections (the world's end)."""

    kind: ClassVar[str] = "tcp"
    has_connection: ClassVar[bool] = True

    def open(self) -> socket.socket:
        s = socket.socket(self._family(), socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, self.port))
            s.listen(4)
        except OSError:
            s.close()
            raise
        s.setblocking(False)
        return s

    def serve(self) -> tuple[socket.socket, None]:
        return self.open(), None

    def accept(self, listener: socket.socket) -> tuple[socket.socket, str] | None:
        try:
            conn, addr = listener.accept()
        except (BlockingIOError, InterruptedError):
            return None
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return conn, f"{addr[0]}:{addr[1]}"


@dataclass(frozen=True)
class TcpConnect(_Address):
    """Connect to ``host:port`` over TCP (the controller's end)."""

    kind: ClassVar[str] = "tcp"
    has_connection: ClassVar[bool] = True
    shareable: ClassVar[bool] = True

    def open(self) -> socket.socket:
        sock = socket.create_connection(self.address, timeout=1.0)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        return sock


@dataclass(frozen=True)
class Udp(_Address):
    """A UDP socket bound to ``host:port`` (``bind=True``: the world's end, replying to its peer)
    or connected to it (the controller's end)."""

    bind: bool = False
    kind: ClassVar[str] = "udp"
    datagram: ClassVar[bool] = True

    def open(self) -> socket.socket:
        s = socket.socket(self._family() if self.bind else socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self.bind:
                s.bind(self.address)
            else:
                s.connect(self.address)
        except OSError:
            s.close()
            raise
        s.setblocking(False)
        return s

    def send_all(self, sock: socket.socket, data: bytes) -> None:
        sock.send(data)


@dataclass(frozen=True)
class SerialEndpoint(Endpoint):
    """``serial:DEVICE:BAUD``: a UART or pseudo-terminal, raw 8N1 (:class:`heliform.link.serial_port.SerialPort`)."""

    device: str
    baud: int
    kind: ClassVar[str] = "serial"

    @property
    def bytes_per_s(self) -> float:
        """What the line carries per direction, bytes/s (8N1)."""
        return self.baud / BITS_PER_BYTE

    def open(self) -> Any:
        from heliform.link.serial_port import SerialPort

        return SerialPort(self)

    def opening(self) -> str:
        return f"open {self}"

    def __str__(self) -> str:
        return f"serial:{self.device}:{self.baud}"


def listen_endpoint(transport: str, host: str, port: int) -> TcpListen | Udp:
    """The world's end of a fleet's ``transport`` (``"tcp"`` or ``"udp"``) on ``host:port``."""
    if transport == "tcp":
        return TcpListen(host, int(port))
    if transport == "udp":
        return Udp(host, int(port), bind=True)
    raise ValueError(f"transport = {transport!r}: expected 'tcp' or 'udp'")


def connect_endpoint(transport: str, host: str, port: int) -> TcpConnect | Udp:
    """The controller's end of a fleet's ``transport`` (``"tcp"`` or ``"udp"``) to ``host:port``."""
    if transport == "tcp":
        return TcpConnect(host, int(port))
    if transport == "udp":
        return Udp(host, int(port))
    raise ValueError(f"transport = {transport!r}: expected 'tcp' or 'udp'")


def parse_serial_endpoint(text: str) -> SerialEndpoint:
    """Parse ``serial:DEVICE:BAUD``; raise ValueError saying what is wrong."""
    if not text.startswith("serial:"):
        raise ValueError(f"{text!r}: a serial endpoint is serial:DEVICE:BAUD")
    device, sep, baud = text[len("serial:"):].rpartition(":")
    if not sep or not device:
        raise ValueError(f"{text!r}: a serial endpoint is serial:DEVICE:BAUD, e.g. serial:/dev/ttyUSB0:921600")
    try:
        rate = int(baud)
    except ValueError:
        raise ValueError(f"{text!r}: baud rate {baud!r} is not an integer") from None
    if not 1200 <= rate <= 20_000_000:
        raise ValueError(f"{text!r}: baud rate {rate} outside 1200..20000000")
    return SerialEndpoint(device, rate)


def parse_endpoint(text: str, option: str = "") -> TcpConnect | Udp | SerialEndpoint:
    """The controller's end named by ``tcp:HOST:PORT``, ``udp:HOST:PORT`` or ``serial:DEVICE:BAUD``.

    ``option`` (e.g. ``"--plant"``) starts the message of a refusal of a TCP/UDP one.

    Raises
    ------
    ValueError
        The text names no valid endpoint (``parse_serial_endpoint``'s message for a bad serial one).
    """
    kind, _, rest = text.partition(":")
    if kind == "serial":
        return parse_serial_endpoint(text)
    if kind in ("tcp", "udp"):
        host, sep, port = rest.rpartition(":")
        if sep and host and port.isdigit() and 1 <= int(port) <= 65535:
            return connect_endpoint(kind, host, int(port))
    prefix = f"{option} " if option else ""
    raise ValueError(f"{prefix}{text!r}: expected tcp:HOST:PORT, udp:HOST:PORT or serial:DEVICE:BAUD")
