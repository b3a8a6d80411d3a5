"""The simulated vehicle's MAVLink radio: one UDP socket to the GCS, with the link faults
(link down, packet loss, added latency) applied both ways, and an optional UDP control socket
on 127.0.0.1 for the launcher and tests; or, for a vehicle stepped in the GCS's own process on
simulated time, :class:`MemoryLink`: the same faults over two queues of datagrams.  Pure
transport: no MAVLink meaning here."""

from __future__ import annotations

import random
import socket
from collections import deque
from typing import Callable, Iterator


class Link:
    def __init__(self, gcs_addr: tuple[str, int], rng: random.Random, now: Callable[[], float],
                 control_port: int | None = None):
        self.gcs_addr, self.rng, self.now = gcs_addr, rng, now
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.ctrl = None
        if control_port is not None:
            self.ctrl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.ctrl.bind(("127.0.0.1", control_port))
            self.ctrl.setblocking(False)
        self.reset()

    def reset(self) -> None:
        self.down_until = 0.0
        self.loss_pct, self.loss_until = 0.0, 0.0
        self.latency_s, self.latency_until = 0.0, 0.0
        self.out_queue: list[tuple[float, bytes]] = []

    # faults ---------------------------------------------------------------
    def drop(self, until: float) -> None:
        self.down_until = until

    def lose(self, pct: float, until: float) -> None:
        self.loss_pct, self.loss_until = pct, until

    def delay(self, seconds: float, until: float) -> None:
        self.latency_s, self.latency_until = seconds, until

    def _passes(self) -> bool:
        now = self.now()
        if now < self.down_until:
            return False
        return not (now < self.loss_until and self.rng.random() * 100 < self.loss_pct)

    # MAVLink bytes --------------------------------------------------------
    def send(self, buf: bytes) -> None:
        if not self._passes():
            return
        now = self.now()
        if now < self.latency_until and self.latency_s > 0:
            self.out_queue.append((now + self.latency_s, buf))
            return
        self._sendto(buf)

    def _sendto(self, buf: bytes) -> None:
        try:
            self.sock.sendto(buf, self.gcs_addr)
        except OSError:
            pass  # nobody listening yet (ICMP port unreachable): UDP is fire-and-forget

    def flush(self) -> None:
        """Send what the latency fault held back and is now due."""
        if not self.out_queue:
            return
        now = self.now()
        due = [b for t, b in self.out_queue if t <= now]
        self.out_queue = [(t, b) for t, b in self.out_queue if t > now]
        for b in due:
            self._sendto(b)

    def received(self) -> Iterator[bytes]:
        """Datagrams from the GCS that got through the link faults."""
        while True:
            try:
                data, _addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError, OSError):
                return
            if self._passes():
                yield data

    # control socket -------------------------------------------------------
    def serve_control(self, handle: Callable[[str], str]) -> None:
        """Answer every pending control datagram with ``handle(line)``."""
        if self.ctrl is None:
            return
        while True:
            try:
                data, addr = self.ctrl.recvfrom(4096)
            except (BlockingIOError, InterruptedError, OSError):
                return
            reply = handle(data.decode(errors="replace").strip())
            try:
                self.ctrl.sendto(reply.encode(), addr)
            except OSError:
                pass  # the asker went away; it will ask again

    def sockets(self) -> list[socket.socket]:
        return [self.sock] + ([self.ctrl] if self.ctrl else [])

    def close(self) -> None:
        self.sock.close()
        if self.ctrl:
            self.ctrl.close()


class MemoryLink(Link):
    """The radio of a vehicle in the same process as its GCS: datagrams in two queues, with the
    same faults as the UDP link (applied on the vehicle's time), no socket and no control port.
    The GCS side puts what it sends with :meth:`deliver` and takes what the vehicle sent from
    ``outbox`` (one datagram a pymavlink frame or several, as over UDP)."""

    def __init__(self, rng: random.Random, now: Callable[[], float] = lambda: 0.0):
        self.gcs_addr, self.rng, self.now = ("memory", 0), rng, now
        self.sock = self.ctrl = None
        self.inbox: deque[bytes] = deque()
        self.outbox: deque[bytes] = deque()
        self.reset()

    def deliver(self, data: bytes) -> None:
        """A datagram from the GCS, for the vehicle's next step."""
        self.inbox.append(bytes(data))

    def _sendto(self, buf: bytes) -> None:
        self.outbox.append(bytes(buf))

    def received(self) -> Iterator[bytes]:
        while self.inbox:
            data = self.inbox.popleft()
            if self._passes():
                yield data

    def serve_control(self, handle: Callable[[str], str]) -> None:
        return None

    def sockets(self) -> list[socket.socket]:
        return []

    def close(self) -> None:
        self.inbox.clear()
