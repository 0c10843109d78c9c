"""Where the robot is: ``tcp/HOST:PORT`` (a simulator, or a serial-to-TCP bridge) or
``serial:/dev/ttyUSB0[@BAUD]`` (a Pioneer's host port), and the byte stream to it.

A Pioneer's host port starts at 9600 baud; ARIA may raise it to 38400 (HOSTBAUD) after
connecting, so a robot configured that way is reached at ``@38400``. The stream is a tiny
:class:`ByteStream` protocol (read with a timeout, write, close) over a socket with
TCP_NODELAY (a 9-byte VEL must not wait for Nagle) or over pyserial.
"""

from __future__ import annotations

import contextlib
import dataclasses
import re
import socket
import threading
import time
from typing import Any, Final, Protocol

from slave.aria.errors import AriaConnectError, AriaLinkError, EndpointError

BAUDS: Final = (9600, 19200, 38400, 57600, 115200)
"""Host-port rates a Pioneer's firmware offers (ArCommands HOSTBAUD codes 0-4)."""
DEFAULT_BAUD: Final = 9600
RETRY: Final = 0.1
"""Pause between attempts while a TCP port refuses connections [s]."""
LINGER: Final = 0.5
"""Longest wait at close for the robot to hang up after our FIN [s]."""

_TCP = re.compile(r"tcp/(?P<host>\[[^\]]+\]|[^:/\s]+):(?P<port>\d+)")
_SERIAL = re.compile(r"serial:(?P<dev>[^@\s]+)(?:@(?P<baud>\d+))?")
FORMS: Final = (
    "tcp/HOST:PORT (e.g. tcp/127.0.0.1:8101)"
    " or serial:DEVICE[@BAUD] (e.g. serial:/dev/ttyUSB0@38400)"
)


@dataclasses.dataclass(frozen=True, slots=True)
class TcpEndpoint:
    """A robot (or simulator, or serial bridge) listening on TCP."""

    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"tcp/{host}:{self.port}"


@dataclasses.dataclass(frozen=True, slots=True)
class SerialEndpoint:
    """A robot's host port on a serial device."""

    device: str
    baud: int = DEFAULT_BAUD

    def __str__(self) -> str:
        return f"serial:{self.device}@{self.baud}"


Endpoint = TcpEndpoint | SerialEndpoint


def parse_endpoint(text: str) -> Endpoint:
    """Parse ``text``; raise EndpointError naming it and the expected forms."""
    if m := _TCP.fullmatch(text):
        port = int(m["port"])
        if not 0 < port < 65536:
            raise EndpointError(f"robot endpoint {text!r}: port {port} is not in 1-65535")
        return TcpEndpoint(m["host"].strip("[]"), port)
    if m := _SERIAL.fullmatch(text):
        baud = int(m["baud"]) if m["baud"] else DEFAULT_BAUD
        if baud not in BAUDS:
            raise EndpointError(
                f"robot endpoint {text!r}: baud {baud} is not one a Pioneer offers {BAUDS}"
            )
        return SerialEndpoint(m["dev"], baud)
    raise EndpointError(f"robot endpoint {text!r} is not of the form {FORMS}")


class ByteStream(Protocol):
    """A bidirectional byte stream to the robot."""

    def read(self, timeout: float) -> bytes:
        """Up to a few KiB, waiting at most ``timeout`` [s]: b"" if nothing came in time.
        Raise AriaLinkError at end of stream or on an error."""
        ...

    def write(self, data: bytes) -> None:
        """Send all of ``data``; raise AriaLinkError on an error."""
        ...

    def close(self) -> None:
        """Release the stream (idempotent)."""
        ...


class SocketStream:
    """A TCP connection with TCP_NODELAY.

    A refused connection is retried every :data:`RETRY` s until ``timeout``: AMRISim closes
    its listening socket while a client's session runs and reopens it a moment after that
    session ends, so a client that reconnects at once can find the port shut. Setting
    ``cancel`` ends the retries at once (a slave told to stop while its robot is gone waited
    out the whole connect deadline).
    """

    def __init__(
        self, endpoint: TcpEndpoint, timeout: float, cancel: threading.Event | None = None
    ) -> None:
        self.endpoint = endpoint
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            try:
                self._sock = socket.create_connection(
                    (endpoint.host, endpoint.port), max(left, 0.01)
                )
                break
            except ConnectionRefusedError as e:
                if left <= RETRY:
                    raise AriaConnectError(
                        f"nothing listens at {endpoint} (connection refused for {timeout:.1f} s): "
                        "check that the robot or AMRISim runs, on that port, with no other client"
                    ) from e
                # a closed port sends no event to wait on: poll it, unless told to stop
                if cancel is None:
                    time.sleep(RETRY)
                elif cancel.wait(RETRY):
                    raise AriaConnectError(f"connecting to {endpoint} cancelled") from e
            except OSError as e:
                raise AriaConnectError(
                    f"cannot connect to the robot at {endpoint}: {e.strerror or e}; check the "
                    "host name and that the robot or AMRISim runs"
                ) from e
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._closed = False

    def read(self, timeout: float) -> bytes:
        try:
            self._sock.settimeout(timeout)
            data = self._sock.recv(4096)
        except TimeoutError:
            return b""
        except OSError as e:
            raise AriaLinkError(f"robot link {self.endpoint}: read failed: {e}") from e
        if not data:
            raise AriaLinkError(f"robot link {self.endpoint}: closed by the robot (EOF)")
        return data

    def write(self, data: bytes) -> None:
        try:
            self._sock.sendall(data)
        except OSError as e:
            raise AriaLinkError(f"robot link {self.endpoint}: write failed: {e}") from e

    def close(self) -> None:
        """Half-close, then drain until the robot hangs up (at most :data:`LINGER` s).

        Closing a socket with unread input makes the kernel send RST and drop what is still
        queued, the last STOP and CLOSE with it; AMRISim reads its clients only every 200 ms
        or less, so the FIN has to wait for it.
        """
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_WR)
            end = time.monotonic() + LINGER
            while (left := end - time.monotonic()) > 0:
                self._sock.settimeout(left)
                if not self._sock.recv(4096):
                    break
        self._sock.close()


class SerialStream:
    """A serial port (8N1, no flow control, as a Pioneer's host port)."""

    def __init__(self, endpoint: SerialEndpoint) -> None:
        # Only a serial robot needs pyserial loaded; it ships no type information.
        import serial  # type: ignore[import-untyped]

        self.endpoint = endpoint
        try:
            self._port: Any = serial.Serial(endpoint.device, endpoint.baud, timeout=0.0)
        except (serial.SerialException, OSError) as e:
            raise AriaConnectError(
                f"cannot open the robot's serial port {endpoint}: {e}; check the device name, "
                "its permissions (group dialout) and that no other program holds it"
            ) from e
        self._error: type[Exception] = serial.SerialException
        self._closed = False

    def read(self, timeout: float) -> bytes:
        try:
            self._port.timeout = timeout
            first = self._port.read(1)
            return first + self._port.read(self._port.in_waiting) if first else b""
        except (self._error, OSError) as e:
            raise AriaLinkError(f"robot link {self.endpoint}: read failed: {e}") from e

    def write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except (self._error, OSError) as e:
            raise AriaLinkError(f"robot link {self.endpoint}: write failed: {e}") from e

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._port.close()


def open_stream(
    endpoint: Endpoint, timeout: float, cancel: threading.Event | None = None
) -> ByteStream:
    """Open the byte stream to ``endpoint`` (TCP connect waits at most ``timeout`` [s], less
    if ``cancel`` is set meanwhile)."""
    if isinstance(endpoint, TcpEndpoint):
        return SocketStream(endpoint, timeout, cancel)
    return SerialStream(endpoint)
