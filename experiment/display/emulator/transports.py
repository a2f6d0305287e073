"""The emulator's transports: how the host's bytes reach an :class:`EmulatorCore`.

:func:`serve_tcp` and :func:`serve_pty` run a core in its own process (``vibrotex emulator``);
:class:`LoopPort` runs one in a thread behind a pyserial-like port (the driver's ``loop://``).
Each is a :class:`~experiment.display.emulator.steps.HostLink` (it only moves bytes) driven by
the one step loop :func:`~experiment.display.emulator.steps.run_steps`.
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time
from collections.abc import Callable

from experiment.display.emulator.config import EmulatorConfig
from experiment.display.emulator.core import EmulatorCore
from experiment.display.emulator.steps import Received, run_steps
from experiment.errors import InputError

__all__ = ["serve_tcp", "serve_pty", "LoopPort", "LOOP_BUFFER"]

#: Bytes the in-process port holds for a host that does not read (then output is lost).
LOOP_BUFFER = 1 << 20


# ----------------------------------------------------------------------------- TCP


class _TcpHost:
    """A listening socket and at most one host: while a host is connected, another
    connection is accepted and closed at once (refused); the host is never dropped for it."""

    def __init__(self, host: str, port: int) -> None:
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.srv.bind((host, port))
        except OSError as exc:
            self.srv.close()
            raise InputError(f"emulator: cannot listen on {host}:{port}: {exc}") from exc
        self.srv.listen(2)
        self.client: socket.socket | None = None
        self.refused = 0

    @property
    def url(self) -> str:
        host, port = self.srv.getsockname()[:2]
        return f"socket://{host}:{port}"

    @property
    def connected(self) -> bool:
        return self.client is not None

    def wait(self, timeout: float) -> Received:
        client = self.client
        ready, _, _ = select.select([self.srv] + ([client] if client else []), [], [], timeout)
        if client is not None and client in ready:  # first: a host that left frees the place
            try:
                data = client.recv(65536)
            except OSError:
                data = b""
            if not data:  # the host closed its end
                return Received(host_lost=self._drop())
            return Received(data)
        if self.srv in ready:
            new, _ = self.srv.accept()
            if self.client is not None:
                self.refused += 1
                new.close()  # one host at a time: the session's host keeps the device
                return Received()
            new.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.client = new
            return Received(new_host=True)
        return Received()

    def send(self, data: bytes) -> bool:
        if self.client is None:
            return True  # nobody to read: dropped, as on a wire
        try:
            self.client.settimeout(1.0)
            self.client.sendall(data)
        except OSError:
            self._drop()
            return False
        return True

    def hang_up(self) -> bool:
        self._drop()
        return True  # the next host may connect

    def _drop(self) -> bool:
        client, self.client = self.client, None
        if client is None:
            return False
        client.close()
        return True

    def close(self) -> None:
        self._drop()
        self.srv.close()


def serve_tcp(
    core: EmulatorCore,
    host: str = "127.0.0.1",
    port: int = 0,
    *,
    announce: Callable[[str], None] = print,
    stop: threading.Event | None = None,
) -> None:
    """Serve ``core`` on TCP until ``stop`` is set (or the process is signalled).

    One host at a time: while a host is connected, other connections are closed at once
    (a local process cannot kick the session's host off). The first line announced is
    ``socket://HOST:PORT``. Stalls and disconnects are scheduled per connection.
    """
    link = _TcpHost(host, port)
    try:
        announce(link.url)
        run_steps(core, link, stop or threading.Event())
    finally:
        link.close()


# ----------------------------------------------------------------------------- pty


class _PtyHost:
    """The master side of a pseudo-terminal whose slave side the host opens."""

    connected = True  # the slave stays open: a host may come and go unseen

    def __init__(self) -> None:
        import tty

        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)

    def wait(self, timeout: float) -> Received:
        ready, _, _ = select.select([self.master], [], [], timeout)
        if not ready:
            return Received()
        try:
            return Received(os.read(self.master, 65536))
        except (BlockingIOError, InterruptedError):
            return Received()
        except OSError:
            return Received(ended=True)

    def send(self, data: bytes) -> bool:
        while data:
            try:
                k = os.write(self.master, data)
            except OSError:  # BlockingIOError: nobody reads, the bytes are lost, as on a wire
                break
            data = data[k:]
        return True

    def hang_up(self) -> bool:
        return False  # the pty closes for good

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


def serve_pty(
    core: EmulatorCore,
    *,
    announce: Callable[[str], None] = print,
    stop: threading.Event | None = None,
) -> None:
    """Serve ``core`` on a new pseudo-terminal; announce the path of its slave side.

    The emulator keeps the slave open, so hosts may open and close it repeatedly; output is
    dropped when nobody reads (as on a real serial line). ``disconnect_after`` closes the
    pty for good (the host then sees EIO).
    """
    link = _PtyHost()
    try:
        announce(os.ttyname(link.slave))
        run_steps(core, link, stop or threading.Event())
    finally:
        link.close()


# ----------------------------------------------------------------------------- loop://


class LoopPort:
    """A pyserial-like port whose far end is an :class:`EmulatorCore` in a thread.

    It offers what the driver uses of ``serial.Serial``: ``read``, ``write``,
    ``in_waiting``, ``reset_input_buffer``, ``timeout``, ``close`` and ``is_open``.
    ``disconnect_after`` makes reads and writes fail as a pulled cable does.
    """

    def __init__(self, config: EmulatorConfig | None = None, *, timeout: float = 0.05) -> None:
        self.core = EmulatorCore(config)
        self.timeout = timeout
        self._to_dev = bytearray()
        self._to_host = bytearray()
        self._cv = threading.Condition()
        self._stop = threading.Event()
        self._lost = False
        self.is_open = True
        self._thread = threading.Thread(target=self._run, name="vibrotex-loop-device", daemon=True)
        self._thread.start()

    # -- the device's side (a HostLink for the step loop, in the device thread) ---------
    def _run(self) -> None:
        run_steps(self.core, _LoopDeviceEnd(self), self._stop, pause=self._stop.wait)

    # -- the host's side (pyserial's interface) -------------------------------------------
    def _check(self) -> None:
        import serial

        if not self.is_open:
            raise serial.SerialException("port is closed")
        if self._lost:
            raise serial.SerialException("loop device disconnected")

    def write(self, data: bytes) -> int:
        """Send bytes to the device."""
        self._check()
        with self._cv:
            self._to_dev += data
            self._cv.notify_all()
        return len(data)

    def read(self, size: int = 1) -> bytes:
        """Read up to ``size`` bytes, waiting at most ``timeout`` seconds for the first."""
        self._check()
        deadline = time.monotonic() + (self.timeout or 0.0)
        with self._cv:
            while not self._to_host and not self._lost:
                left = deadline - time.monotonic()
                if left <= 0:
                    return b""
                self._cv.wait(left)
            data = bytes(self._to_host[:size])
            del self._to_host[:size]
        if not data:
            self._check()
        return data

    @property
    def in_waiting(self) -> int:
        """Bytes ready to read."""
        with self._cv:
            return len(self._to_host)

    def reset_input_buffer(self) -> None:
        """Discard unread bytes."""
        with self._cv:
            self._to_host.clear()

    def flush(self) -> None:
        """Nothing to flush (writes are immediate)."""

    def close(self) -> None:
        """Disconnect (the device ramps to zero) and stop the device thread."""
        if not self.is_open:
            return
        self.is_open = False
        with self._cv:
            self._to_dev.clear()
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        self._thread.join(timeout=2.0)
        now = time.monotonic()
        self.core.link_lost(now)
        self.core.tick(now + 0.05)  # the device runs on until its output ramp has ended


class _LoopDeviceEnd:
    """The device's end of a :class:`LoopPort`: two byte buffers under one condition."""

    def __init__(self, port: LoopPort) -> None:
        self.port = port

    @property
    def connected(self) -> bool:
        return not self.port._lost

    def wait(self, timeout: float) -> Received:
        p = self.port
        with p._cv:
            if not p._to_dev:
                p._cv.wait(timeout)
            data = bytes(p._to_dev)
            p._to_dev.clear()
        return Received(data)

    def send(self, data: bytes) -> bool:
        p = self.port
        if p._lost:
            return True  # the cable is pulled: output goes nowhere
        with p._cv:
            if len(p._to_host) < LOOP_BUFFER:  # else lost, as in a full UART FIFO
                p._to_host += data
            p._cv.notify_all()
        return True

    def hang_up(self) -> bool:
        self.port._lost = True  # reads and writes now fail
        return True  # the device runs on
