"""Telemetry logs: every MAVLink packet between the GCS and each vehicle, both ways, in the
standard ``.tlog`` format (for every packet: an 8-byte big-endian timestamp in microseconds since
the Unix epoch, then the packet's bytes exactly as they crossed), which pymavlink
(``mavutil.mavlink_connection(path)``), MAVExplorer, UAV Log Viewer and QGroundControl replay.

MAVSDK gives no copy of what it sends (its forwarding connections carry what it receives and
its broadcasts, but not the setpoints, commands and parameter writes it targets at one vehicle;
measured), so the log is taken on the wire: a relay per UDP vehicle connection sits between the
vehicle's address and MAVSDK on the loopback.  The vehicle still talks to the fleet file's
address; MAVSDK talks to ``udpout://127.0.0.1:<relay port>``.  Datagrams are forwarded first and
parsed into packets (pymavlink's parser, one per direction) after, on one daemon thread that
waits at most :data:`POLL_S` for a packet, so the relay adds no more than a loopback hop to
either direction.  Connections that are not UDP (serial, TCP) are not relayed and get no tlog;
:meth:`TlogRelay.add` says so by returning None.
"""

from __future__ import annotations

import logging
import selectors
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

log = logging.getLogger("gcs.tlog")

POLL_S = 0.2          # s the relay thread waits for a datagram before it looks at its stop flag
FLUSH_S = 1.0         # s between flushes of the tlog files
MAX_DATAGRAM = 65535


@dataclass
class _Leg:
    """One relayed vehicle connection."""

    name: str
    vehicle_sock: socket.socket          # towards the vehicle (bound to the fleet file's port for udpin)
    gcs_sock: socket.socket              # towards MAVSDK on the loopback
    vehicle_addr: tuple | None           # where the vehicle is (udpout: given; udpin: learned)
    learn: bool                          # udpin: the vehicle is wherever it last sent from
    out: object                          # the open .tlog file
    path: Path
    mavsdk_addr: tuple | None = None     # MAVSDK's socket, learned from its first datagram
    parsers: dict = field(default_factory=dict)
    packets: int = 0
    bad: int = 0


def _parse_udp(url: str) -> tuple[str, str, int] | None:
    """('udpin'|'udpout', host, port) of a UDP MAVSDK URL, None for other kinds."""
    kind, sep, rest = url.partition("://")
    if not sep or kind not in ("udpin", "udpout", "udp"):
        return None
    host, _, port = rest.rpartition(":")
    if not port.isdigit():
        return None
    return ("udpin" if kind == "udp" else kind), (host or "0.0.0.0"), int(port)


class TlogRelay:
    """Relays and logs the UDP vehicle connections of one flight; ``start()`` after ``add()``ing
    every vehicle, ``stop()`` at the end (closes the files; never blocks more than a second)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.legs: list[_Leg] = []
        self._sel = selectors.DefaultSelector()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def add(self, name: str, sysid: int, url: str) -> str | None:
        """Relay one vehicle connection; the URL MAVSDK is to use instead, or None when the
        connection is not UDP (it is then used as it is, without a tlog).  OSError if the
        fleet file's port cannot be bound (the caller names it, as for MAVSDK's own bind)."""
        parsed = _parse_udp(url)
        if parsed is None:
            return None
        kind, host, port = parsed
        vs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if kind == "udpin":
                vs.bind((host, port))
                vehicle_addr = None
            else:
                vs.bind(("0.0.0.0", 0))
                vehicle_addr = (socket.gethostbyname(host), port)
            gs.bind(("127.0.0.1", 0))
        except OSError:
            vs.close()
            gs.close()
            raise
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / f"vehicle-{sysid}.tlog"
        leg = _Leg(name, vs, gs, vehicle_addr, kind == "udpin", open(path, "wb", buffering=1 << 16), path)
        for direction in ("in", "out"):
            p = mavlink.MAVLink(None)
            p.robust_parsing = True
            leg.parsers[direction] = p
        vs.setblocking(False)
        gs.setblocking(False)
        self._sel.register(vs, selectors.EVENT_READ, (leg, "in"))
        self._sel.register(gs, selectors.EVENT_READ, (leg, "out"))
        self.legs.append(leg)
        return f"udpout://127.0.0.1:{gs.getsockname()[1]}"

    def start(self) -> None:
        if self.legs and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="tlog-relay", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        last_flush = time.monotonic()
        while not self._stop.is_set():
            for key, _ in self._sel.select(POLL_S):
                leg, direction = key.data
                try:
                    self._relay(leg, direction, key.fileobj)
                except OSError as exc:  # a send to a vehicle gone away: the link's own watch sees it
                    log.debug("%s: relay %s: %s", leg.name, direction, exc)
            now = time.monotonic()
            if now - last_flush >= FLUSH_S:
                last_flush = now
                for leg in self.legs:
                    leg.out.flush()

    def _relay(self, leg: _Leg, direction: str, sock: socket.socket) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                return
            if direction == "in":
                if leg.learn:
                    leg.vehicle_addr = addr
                if leg.mavsdk_addr is not None:
                    leg.gcs_sock.sendto(data, leg.mavsdk_addr)
            else:
                leg.mavsdk_addr = addr
                if leg.vehicle_addr is not None:
                    leg.vehicle_sock.sendto(data, leg.vehicle_addr)
            self._write(leg, direction, data)

    @staticmethod
    def _write(leg: _Leg, direction: str, data: bytes) -> None:
        stamp = struct.pack(">Q", int(time.time() * 1e6))
        try:
            msgs = leg.parsers[direction].parse_buffer(data) or []
        except Exception as exc:  # noqa: BLE001 - pymavlink raises on some malformed input; counted
            leg.bad += 1
            log.debug("%s: unparsable datagram (%s)", leg.name, exc)
            return
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                leg.bad += 1
                continue
            leg.out.write(stamp + m.get_msgbuf())
            leg.packets += 1

    def stop(self, timeout: float = 1.0) -> dict[str, dict]:
        """Stop relaying, close the files; per vehicle name: the tlog's path and packet counts."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                log.error("the tlog relay did not stop within %.1f s; its files are closed under it", timeout)
        out = {}
        for leg in self.legs:
            for s in (leg.vehicle_sock, leg.gcs_sock):
                try:
                    self._sel.unregister(s)
                except (KeyError, ValueError):
                    pass
                s.close()
            leg.out.close()
            out[leg.name] = {"path": str(leg.path), "packets": leg.packets, "bad": leg.bad}
        self._sel.close()
        return out
