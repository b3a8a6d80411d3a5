"""A simulated RTK base station with its own NTRIP caster on 127.0.0.1.

The base stands at the site (``--lat/--lon/--alt``) and sends, every epoch (``--rate`` Hz), MSM4
observations of four constellations (1074 GPS, 1084 GLONASS, 1094 Galileo, 1124 BeiDou; eight
satellites, two signals each) and, every ``STATION_EVERY_S``, its station position (1006: ECEF
antenna reference point and height).  Frames are built from pyrtcm's tables
(:mod:`sitl.rtcm_encode`), so they are well-formed RTCM 3 with a valid CRC-24Q; the observation
values are plausible, not a physical constellation (no receiver here solves with them).

The caster speaks NTRIP 1.0 (``ICY 200 OK``, raw stream) and 2.0 (``HTTP/1.1``, chunked
``gnss/data``), with HTTP Basic authentication (401 when wrong), a source table for ``GET /`` and
for a mountpoint it does not have, and the GGA a VRS client sends (header ``Ntrip-GGA`` or in the
stream), which it records.  Faults (control socket or ``--inject``, T from launch):
``rtk-loss@T+D`` (no corrections for D s; connections stay open, as a base whose radio or
receiver stalled) and ``rtk-corrupt@T+D,pct=P`` (P % of frames sent with a broken CRC).

Run: ``python -m sitl.rtk_base --lat 47.37 --lon 8.54 --alt 420 --port 0``; it prints
``rtk base up: ntrip://USER:PASS@127.0.0.1:PORT/MOUNT`` and then ``rtk base READY``.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import math
import random
import signal
import sys
import time

import pymap3d

from .faults import FaultSpecError, parse_fault
from .rtcm_encode import encode

STATION_EVERY_S = 5.0
MSM4_TYPES = (1074, 1084, 1094, 1124)
SATS_PER_SYSTEM = 8
SIGNAL_MASK = (1 << (32 - 2)) | (1 << (32 - 16))  # two signals (e.g. L1 C/A, L2/L5)
LIGHT_MS = 299792.458  # m per millisecond


class RtcmSource:
    """Frames of one base, epoch by epoch (deterministic for a seed)."""

    def __init__(self, lat: float, lon: float, alt: float, station_id: int = 42, seed: int = 0):
        self.station_id = station_id
        self.ecef = pymap3d.geodetic2ecef(lat, lon, alt)
        self.rng = random.Random(seed)
        self.sats = {t: sorted(self.rng.sample(range(1, 33), SATS_PER_SYSTEM)) for t in MSM4_TYPES}
        self.ranges = {(t, s): self.rng.uniform(20e3, 26e3) for t in MSM4_TYPES for s in self.sats[t]}  # km
        self.last_station = -math.inf

    def station(self) -> bytes:
        x, y, z = self.ecef
        return encode(1006, {"DF003": self.station_id, "DF022": 1, "DF023": 1, "DF024": 1, "DF025": x, "DF026": y,
                             "DF027": z, "DF028": 1.5})

    def epoch(self, t: float) -> list[bytes]:
        """The frames of the epoch at wall time ``t`` (s): station position when due, then MSM4s."""
        frames = []
        if t - self.last_station >= STATION_EVERY_S:
            self.last_station = t
            frames.append(self.station())
        tow_ms = int((t % 604800) * 1000)
        for k, mt in enumerate(MSM4_TYPES):
            sats = self.sats[mt]
            satmask = sum(1 << (64 - s) for s in sats)
            nsig = bin(SIGNAL_MASK).count("1")
            vals = {"DF003": self.station_id, "DF004": tow_ms, "DF393": int(k < len(MSM4_TYPES) - 1),
                    "DF394": satmask, "DF395": SIGNAL_MASK, "DF396": (1 << (len(sats) * nsig)) - 1}
            for i, s in enumerate(sats, 1):
                rng_ms = (self.ranges[(mt, s)] * 1000 + 50.0 * math.sin(t / 300 + s)) / LIGHT_MS
                vals[f"DF397_{i:02d}"] = int(rng_ms)
                vals[f"DF398_{i:02d}"] = (rng_ms % 1.0) // 2 ** -10 * 2 ** -10
            for c in range(1, len(sats) * nsig + 1):
                vals[f"DF400_{c:02d}"] = self.rng.uniform(-5e-4, 5e-4)
                vals[f"DF401_{c:02d}"] = self.rng.uniform(-1e-3, 1e-3)
                vals[f"DF402_{c:02d}"] = 15
                vals[f"DF403_{c:02d}"] = self.rng.randint(38, 50)
            frames.append(encode(mt, vals))
        return frames


class Caster:
    """The NTRIP caster: one mountpoint of this base, fanned out to every connected client."""

    def __init__(self, source: RtcmSource, *, mount: str = "SIM", user: str = "sim", password: str = "sim",
                 rate_hz: float = 1.0, faults=()):
        self.source, self.mount, self.user, self.password, self.rate_hz = source, mount, user, password, rate_hz
        self.clients: set[asyncio.Queue] = set()
        self.t0 = time.monotonic()
        self.pending = sorted(faults, key=lambda f: f.at_s)
        self.loss_until = 0.0
        self.corrupt_pct, self.corrupt_until = 0.0, 0.0
        self.ggas: list[str] = []
        self.frames_sent = 0
        self.bytes_sent = 0
        self.rng = random.Random(7)
        self.port = 0
        self.sent_log = None  # file: one "CRC,monotonic s" line per frame sent (latency benchmark)

    def now(self) -> float:
        return time.monotonic() - self.t0

    def inject(self, spec: str) -> str:
        f = parse_fault(spec)
        if f.kind not in ("rtk-loss", "rtk-corrupt"):
            raise FaultSpecError(f"fault spec {spec!r}: the base takes rtk-loss or rtk-corrupt")
        self.pending.append(type(f)(f.kind, f.sysid, self.now() + f.at_s, f.duration_s, f.params))
        self.pending.sort(key=lambda x: x.at_s)
        return f.to_spec()

    def _apply_faults(self) -> None:
        while self.pending and self.pending[0].at_s <= self.now():
            f = self.pending.pop(0)
            until = self.now() + (f.duration_s or 0.0)
            if f.kind == "rtk-loss":
                self.loss_until = until
            else:
                self.corrupt_pct, self.corrupt_until = float(f.params["pct"]), until

    def sourcetable(self) -> bytes:
        lat, lon, _ = pymap3d.ecef2geodetic(*self.source.ecef)
        row = (f"STR;{self.mount};Simulated base;RTCM 3.3;1006(5),1074(1),1084(1),1094(1),1124(1);2;GPS+GLO+GAL+BDS;"
               f"SIM;SIM;{lat:.4f};{lon:.4f};0;0;formation-gcs;none;B;N;2400;\r\n")
        return (row + "ENDSOURCETABLE\r\n").encode()

    async def broadcast(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while True:
            self._apply_faults()
            if self.now() >= self.loss_until:
                corrupt = self.now() < self.corrupt_until
                for frame in self.source.epoch(time.time()):
                    if corrupt and self.rng.random() * 100 < self.corrupt_pct:
                        frame = frame[:-1] + bytes([frame[-1] ^ 0xFF])  # CRC no longer matches
                    self.frames_sent += 1
                    self.bytes_sent += len(frame)
                    if self.sent_log is not None:
                        self.sent_log.write(f"{frame[-3:].hex()},{time.monotonic():.6f}\n")
                    for q in list(self.clients):
                        if q.qsize() < 256:
                            q.put_nowait(frame)
            next_t += period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))

    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            await self._serve(reader, writer)
        except (ConnectionError, asyncio.IncompleteReadError, asyncio.LimitOverrunError):
            pass  # the client went away
        finally:
            writer.close()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10.0)
        lines = head.decode(errors="replace").split("\r\n")
        parts = lines[0].split()
        path = parts[1].lstrip("/") if len(parts) > 1 else ""
        headers = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:] if ":" in ln)}
        v2 = "ntrip/2" in headers.get("ntrip-version", "").lower()
        if headers.get("ntrip-gga"):
            self.ggas.append(headers["ntrip-gga"])
        if path != self.mount:
            body = self.sourcetable()
            status = "HTTP/1.1 200 OK" if v2 else "SOURCETABLE 200 OK"
            ntrip = "Ntrip-Version: Ntrip/2.0\r\n" if v2 else ""
            writer.write(f"{status}\r\n{ntrip}Server: formation-gcs-sim-caster\r\nContent-Type: gnss/sourcetable\r\n"
                         f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode() + body)
            await writer.drain()
            return
        want = "Basic " + base64.b64encode(f"{self.user}:{self.password}".encode()).decode()
        if headers.get("authorization") != want:
            writer.write(f"HTTP/1.{1 if v2 else 0} 401 Unauthorized\r\nWWW-Authenticate: Basic realm=\"/{self.mount}\"\r\n"
                         "Content-Length: 0\r\nConnection: close\r\n\r\n".encode())
            await writer.drain()
            return
        if v2:
            writer.write(b"HTTP/1.1 200 OK\r\nNtrip-Version: Ntrip/2.0\r\nServer: formation-gcs-sim-caster\r\n"
                         b"Content-Type: gnss/data\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n")
        else:
            writer.write(b"ICY 200 OK\r\n\r\n")
        await writer.drain()
        q: asyncio.Queue = asyncio.Queue()
        self.clients.add(q)
        gga = asyncio.create_task(self._read_gga(reader))
        try:
            while not gga.done():
                try:
                    frame = await asyncio.wait_for(q.get(), 1.0)
                except asyncio.TimeoutError:
                    continue
                writer.write(f"{len(frame):X}\r\n".encode() + frame + b"\r\n" if v2 else frame)
                await writer.drain()
        finally:
            self.clients.discard(q)
            gga.cancel()

    async def _read_gga(self, reader: asyncio.StreamReader) -> None:
        """GGA sentences the client sends in the stream (NTRIP 1 VRS, and later updates)."""
        while True:
            line = await reader.readline()
            if not line:
                return
            text = line.decode(errors="replace").strip()
            if "GGA" in text[:7]:
                self.ggas.append(text)

    def stats(self) -> str:
        return (f"clients={len(self.clients)} frames={self.frames_sent} bytes={self.bytes_sent} ggas={len(self.ggas)} "
                f"lost={int(self.now() < self.loss_until)}")


class _Control(asyncio.DatagramProtocol):
    def __init__(self, caster: Caster):
        self.caster = caster

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        line = data.decode(errors="replace").strip()
        if line == "ping":
            reply = "pong"
        elif line == "stats":
            reply = self.caster.stats()
        elif line.startswith("inject "):
            try:
                reply = "ok " + self.caster.inject(line[7:])
            except FaultSpecError as exc:
                reply = f"error {exc}"
        else:
            reply = f"error unknown control command {line!r}"
        self.transport.sendto(reply.encode(), addr)


async def serve(args) -> None:
    faults = [parse_fault(s) for s in args.inject]
    caster = Caster(RtcmSource(args.lat, args.lon, args.alt, args.station_id, args.seed), mount=args.mount,
                    user=args.user, password=args.password, rate_hz=args.rate, faults=faults)
    if args.sent_log:
        caster.sent_log = open(args.sent_log, "w", buffering=1)
    server = await asyncio.start_server(caster.handle, "127.0.0.1", args.port)
    port = server.sockets[0].getsockname()[1]
    loop = asyncio.get_running_loop()
    if args.control_port is not None:
        await loop.create_datagram_endpoint(lambda: _Control(caster), local_addr=("127.0.0.1", args.control_port))
    print(f"rtk base up: ntrip://{args.user}:{args.password}@127.0.0.1:{port}/{args.mount}", flush=True)
    print("rtk base READY", flush=True)
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    task = asyncio.create_task(caster.broadcast())
    parent = __import__("os").getppid()
    while not stop.is_set():
        try:
            await asyncio.wait_for(stop.wait(), 1.0)
        except asyncio.TimeoutError:
            if __import__("os").getppid() != parent:
                break  # launcher gone: never outlive it
    task.cancel()
    server.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.rtk_base", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lat", type=float, required=True)
    ap.add_argument("--lon", type=float, required=True)
    ap.add_argument("--alt", type=float, default=0.0, help="m AMSL")
    ap.add_argument("--port", type=int, default=0, help="TCP port on 127.0.0.1 (0: any free)")
    ap.add_argument("--mount", default="SIM")
    ap.add_argument("--user", default="sim")
    ap.add_argument("--password", default="sim")
    ap.add_argument("--station-id", type=int, default=42)
    ap.add_argument("--rate", type=float, default=1.0, help="epochs per second")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--control-port", type=int, default=None)
    ap.add_argument("--sent-log", default=None, help="file: CRC and send time of every frame (benchmarks)")
    ap.add_argument("--inject", action="append", default=[], help="rtk-loss@T+D or rtk-corrupt@T+D,pct=P")
    args = ap.parse_args(argv)
    try:
        for s in args.inject:
            parse_fault(s)
    except FaultSpecError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        asyncio.run(serve(args))
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
