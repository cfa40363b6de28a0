"""A serial line that reads and writes like a non-blocking stream socket.

``serial:DEVICE:BAUD`` (e.g. ``serial:/dev/ttyUSB0:921600``) names a UART or a pseudo-terminal.
The port is opened with pyserial (the library pymavlink's own serial support,
``mavutil.mavserial``, is built on), in raw 8N1 mode at the given baud rate, without flow
control, and then used through its file descriptor without blocking. Both ends of the HIL
link (``sitl.hil_link``, ``fcs.plant_link``) treat it like a TCP connection: a byte stream,
split into frames by :class:`heliform.link.frames.FrameReader`. A serial line has no
connection state: the link is up once a HEARTBEAT has been seen, and a peer that goes away
is noticed by its silence.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from heliform.link.endpoints import SerialEndpoint

__all__ = ["SerialPort"]


class SerialPort:
    """An open serial port with the socket calls the HIL links use: ``recv``, ``send``, ``fileno``, ``close``.

    Parameters
    ----------
    endpoint : SerialEndpoint

    Raises
    ------
    OSError
        The device cannot be opened (``serial.SerialException`` is an ``OSError``).
    """

    def __init__(self, endpoint: SerialEndpoint) -> None:
        import serial  # pyserial; imported here so TCP/UDP users never need it

        self.endpoint = endpoint
        self._port = serial.Serial(endpoint.device, endpoint.baud, bytesize=8, parity="N", stopbits=1,
                                   timeout=0, write_timeout=0, rtscts=False, xonxoff=False, exclusive=False)
        self._fd = self._port.fileno()
        os.set_blocking(self._fd, False)

    def fileno(self) -> int:
        return self._fd

    def recv(self, size: int) -> bytes:
        """Bytes available now (raises BlockingIOError when none); never b'' for an open port."""
        data = os.read(self._fd, size)
        if not data:  # a pty whose other side is closed reads EOF: treat as nothing yet
            raise BlockingIOError
        return data

    def send(self, data: bytes) -> int:
        """Write what the driver takes now; return the count (BlockingIOError when it takes nothing)."""
        return os.write(self._fd, data)

    def sendall(self, data: bytes) -> None:
        """Write as much as the driver takes now; the rest is dropped by the caller's rules."""
        view = memoryview(data)
        while view:
            sent = os.write(self._fd, view)
            view = view[sent:]

    def close(self) -> None:
        self._port.close()
