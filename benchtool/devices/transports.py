"""Byte transports for the device drivers: a small `Transport` Protocol and its pyserial implementation.

A driver (commands, parsing) talks to a transport (bytes), never to pyserial directly, so a driver can be
tested byte for byte against anything that moves bytes (tests/devices uses an in-memory one wired to the
scale emulator) and run over any pyserial URL: a device path, a pty, ``loop://``, ``spy://...``,
``socket://host:port``, ``rfc2217://host:port``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable


class TransportError(OSError):
    """The transport could not be opened, or failed while moving bytes."""


@runtime_checkable
class Transport(Protocol):
    def read(self, max_bytes: int) -> bytes:
        """Up to max_bytes, waiting at most the transport's short timeout; b"" when nothing came."""
        ...

    def write(self, data: bytes) -> None: ...
    def close(self) -> None: ...


class SerialTransport:
    """pyserial's `serial_for_url`, with a short read timeout so the reader thread stays responsive."""

    def __init__(self, url: str, baud: int = 9600, read_timeout_s: float = 0.02) -> None:
        import serial  # pyserial

        self.url = url
        try:
            self._port = serial.serial_for_url(url, baudrate=baud, timeout=read_timeout_s)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise TransportError(f"cannot open {url!r}: {exc}") from exc

    def read(self, max_bytes: int) -> bytes:
        waiting = self._port.in_waiting
        return self._port.read(max(1, min(max_bytes, waiting or 1)))

    def write(self, data: bytes) -> None:
        self._port.write(data)
        self._port.flush()

    def close(self) -> None:
        self._port.close()
