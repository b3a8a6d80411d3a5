"""RTK corrections: RTCM 3 from a source, checked, counted and handed to every vehicle.

Sources (``--rtk SOURCE`` or ``rtk: SOURCE`` in the fleet file):

* ``ntrip://[USER:PASS@]HOST[:PORT]/MOUNT[?version=1|2]`` - an NTRIP caster, through pygnssutils'
  :class:`GNSSNTRIPClient` (NTRIP 1.0 and 2.0, HTTP Basic authentication, the GGA sentence that
  VRS casters need: sent every 10 s from the fleet's present position).  The client runs in its
  own daemon thread and hands frames over through a queue; it wakes the event loop through its
  ``app.set_event`` hook, so nothing here blocks the loop.  Its own retries are off: this module
  reconnects, with back-off, so that every outage is seen and logged once.
* ``tcp:HOST:PORT`` - a raw RTCM stream (a base station's TCP server), asyncio streams.
* ``serial:DEVICE[:BAUD]`` - a base station on a serial port (pyserial, read in a thread).
* ``file:PATH`` - recorded RTCM, replayed one epoch per second (an epoch ends with an MSM frame
  whose multiple-message bit is 0), from the start again at the end: for rehearsal.

Every byte goes through :class:`gcs.rtk.rtcm_frames.RtcmFramer` (CRC-24Q; broken frames dropped and
counted).  :class:`CorrectionsFeed` keeps the statistics the operator sees: age of the last
frame, rate (bytes/s over the last 5 s), message types, base station id, frames dropped,
reconnects and the last error.  Times are ``time.monotonic()`` seconds.
"""

from __future__ import annotations

import asyncio
import logging
import os
import queue
import threading
import time
import urllib.parse
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Awaitable, Callable

from .rtcm_frames import Frame, RtcmFramer
from ..tasks import with_timeout

log = logging.getLogger("gcs.rtk")
# pygnssutils logs each failure at ERROR; this module reports every one itself (events, one line)
logging.getLogger("pygnssutils").setLevel(logging.CRITICAL)

BACKOFF_S = (0.5, 1.0, 2.0, 4.0, 8.0)  # waits before reconnect attempts; the last one repeats
RATE_WINDOW_S = 5.0
GGA_INTERVAL_S = 10
NTRIP_TIMEOUT_S = 5  # inactivity: no data this long and the connection is dropped and made again
STATS_EVERY_S = 10.0  # how often the statistics go to the event log
MAX_SEND = 720       # bytes MAVSDK's RTK plugin carries in one call (4 GPS_RTCM_DATA fragments of 180)


class CorrectionsError(ValueError):
    """A corrections source that cannot work: one line naming the source and what is wrong."""


@dataclass(frozen=True)
class CorrectionSource:
    kind: str                # ntrip | tcp | serial | file
    text: str                # as the user gave it, password hidden
    host: str = ""
    port: int = 0
    mount: str = ""
    user: str = ""
    password: str = ""
    version: str = "2.0"
    path: str = ""
    baud: int = 115200


def _hide(url: str) -> str:
    p = urllib.parse.urlsplit(url)
    if p.password:
        return url.replace(f":{p.password}@", ":***@", 1)
    return url


def parse_source(text: str) -> CorrectionSource:
    """Parse a ``--rtk`` source; :class:`CorrectionsError` (one line) if it is malformed."""
    t = text.strip()
    kind = t.split(":", 1)[0].lower()
    usage = ("expected ntrip://[USER:PASS@]HOST[:PORT]/MOUNT, tcp:HOST:PORT, serial:DEVICE[:BAUD] or "
             "file:PATH")
    if kind == "ntrip":
        p = urllib.parse.urlsplit(t)
        mount = p.path.lstrip("/")
        try:
            port = p.port or 2101
        except ValueError:
            raise CorrectionsError(f"--rtk {_hide(t)!r}: the port is not a number 1..65535") from None
        if not p.hostname or not mount or "/" in mount:
            raise CorrectionsError(f"--rtk {_hide(t)!r}: an NTRIP source needs a host and one mountpoint "
                                   f"(ntrip://[USER:PASS@]HOST[:PORT]/MOUNT)")
        q = urllib.parse.parse_qs(p.query)
        version = {"1": "1.0", "1.0": "1.0", "2": "2.0", "2.0": "2.0"}.get((q.get("version") or ["2"])[0])
        if version is None:
            raise CorrectionsError(f"--rtk {_hide(t)!r}: version must be 1 or 2")
        return CorrectionSource("ntrip", _hide(t), host=p.hostname, port=port, mount=mount,
                                user=urllib.parse.unquote(p.username or ""),
                                password=urllib.parse.unquote(p.password or ""), version=version)
    if kind == "tcp":
        host, _, port = t[4:].rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise CorrectionsError(f"--rtk {t!r}: expected tcp:HOST:PORT")
        return CorrectionSource("tcp", t, host=host, port=int(port))
    if kind == "serial":
        dev, _, baud = t[7:].partition(":")
        if not dev or (baud and not baud.isdigit()):
            raise CorrectionsError(f"--rtk {t!r}: expected serial:DEVICE[:BAUD]")
        return CorrectionSource("serial", t, path=dev, baud=int(baud or 115200))
    if kind == "file":
        path = t[5:]
        if not path:
            raise CorrectionsError(f"--rtk {t!r}: expected file:PATH")
        return CorrectionSource("file", t, path=path)
    raise CorrectionsError(f"--rtk {_hide(t)!r}: unknown source; {usage}")


@dataclass
class CorrectionsStats:
    """What the operator and the logs see of the corrections."""

    source: str
    connected: bool = False
    frames: int = 0
    frames_bad: int = 0
    bytes: int = 0
    last_frame: float | None = None          # monotonic s
    first_frame: float | None = None
    msg_types: Counter = field(default_factory=Counter)
    station_id: int | None = None
    reconnects: int = 0
    last_error: str = ""
    send_failures: int = 0
    _window: deque = field(default_factory=deque)  # (t, bytes)

    def age(self, now: float | None = None) -> float:
        """Seconds since the last valid frame (inf before the first)."""
        if self.last_frame is None:
            return float("inf")
        return (time.monotonic() if now is None else now) - self.last_frame

    def rate(self, now: float | None = None) -> float:
        """Bytes per second over the last RATE_WINDOW_S."""
        now = time.monotonic() if now is None else now
        while self._window and now - self._window[0][0] > RATE_WINDOW_S:
            self._window.popleft()
        if not self._window:
            return 0.0
        span = max(min(RATE_WINDOW_S, now - (self.first_frame or now)), 1.0)
        # a copy first: the NTRIP client's thread appends while the TUI's redraw asks (tuple() copies
        # under the GIL; iterating the deque itself raised "deque mutated during iteration" in a CI run)
        return sum(b for _, b in tuple(self._window)) / span

    def add(self, frame: Frame, now: float) -> None:
        self.frames += 1
        self.bytes += len(frame.raw)
        self.last_frame = now
        self.first_frame = self.first_frame or now
        self.msg_types[frame.msg_type] += 1
        if frame.msg_type in (1005, 1006) and frame.station_id is not None:
            self.station_id = frame.station_id
        self._window.append((now, len(frame.raw)))

    def to_dict(self, now: float | None = None) -> dict:
        age = self.age(now)
        return {"source": self.source, "connected": self.connected, "frames": self.frames,
                "frames_bad": self.frames_bad, "bytes": self.bytes, "age_s": None if age == float("inf") else round(age, 2),
                "rate_bps": round(self.rate(now), 1), "msg_types": {str(k): v for k, v in sorted(self.msg_types.items())},
                "station_id": self.station_id, "reconnects": self.reconnects, "last_error": self.last_error,
                "send_failures": self.send_failures}


class _Fatal(Exception):
    """A source failure that retrying cannot mend (credentials, mountpoint, absent device)."""


# --------------------------------------------------------------------------- the sources
# each: async generator of byte chunks (or an int: that many broken frames its own parser dropped);
# raises _Fatal or OSError/TimeoutError (retried)

class _NtripApp:
    """The ``app`` pygnssutils' client reports to: it wakes our loop and records status lines."""

    def __init__(self, loop: asyncio.AbstractEventLoop, wake: asyncio.Event, position: Callable[[], tuple]):
        self.loop, self.wake, self.position = loop, wake, position
        self.status: list[str] = []

    def _wake(self) -> None:
        try:
            self.loop.call_soon_threadsafe(self.wake.set)
        except RuntimeError:
            pass  # the loop has closed: the client thread outlived the flight by a moment, nothing to wake

    def set_event(self, _kind) -> None:
        self._wake()

    def dialog(self, _which):
        return self

    def set_controls(self, _status, msgt) -> None:
        self.status.append(str(msgt[0]))
        self._wake()

    def get_coordinates(self) -> dict:
        lat, lon, alt = self.position()
        return {"connection": "connected", "lat": lat, "lon": lon, "alt": alt, "sep": 0, "sip": 12,
                "fix": "3D", "hdop": 1.0, "diffage": 0, "diffstation": 0}


def _ntrip_client_class():
    from pygnssutils import GNSSNTRIPClient

    class CountingClient(GNSSNTRIPClient):
        """pygnssutils' client, counting the frames its parser drops (CRC-24Q or structure)."""

        dropped = 0

        def _error_handler(self, err: Exception):
            self.dropped += 1
            super()._error_handler(err)

    return CountingClient


async def _ntrip_chunks(src: CorrectionSource, position: Callable[[], tuple]):
    loop = asyncio.get_running_loop()
    wake = asyncio.Event()
    app = _NtripApp(loop, wake, position)
    out: queue.Queue = queue.Queue()
    client = _ntrip_client_class()(app=app, retries=0, retryinterval=1, timeout=NTRIP_TIMEOUT_S, verbosity=0)
    dropped = 0
    lat, lon, alt = position()
    client.run(server=src.host, port=src.port, mountpoint=src.mount, version=src.version,
               ntripuser=src.user or "anon", ntrippassword=src.password or "password",
               ggainterval=GGA_INTERVAL_S, ggamode=0, reflat=lat, reflon=lon, refalt=alt, output=out,
               # run()'s default stopevent is one Event shared by every client of the process: the
               # previous connection's thread stopping would stop this one (seen in CI). Each its own.
               stopevent=threading.Event())
    try:
        while True:
            got = False
            if client.dropped > dropped:  # broken frames the client's parser threw away: counted as ours
                yield client.dropped - dropped
                dropped = client.dropped
            while True:
                try:
                    raw, parsed = out.get_nowait()
                except queue.Empty:
                    break
                if isinstance(raw, (bytes, bytearray)) and raw[:1] == b"\xd3":
                    got = True
                    yield bytes(raw)
                elif isinstance(raw, list):  # the caster sent its source table: our mountpoint is not in it
                    mounts = ", ".join(row[0] for row in raw if row) or "none"
                    raise _Fatal(f"mountpoint {src.mount!r} is not in the caster's source table (it has: {mounts})")
            if not client.connected and not got and out.empty():
                code = client.status.get("code") if isinstance(client.status, dict) else None
                text = app.status[-1] if app.status else "connection closed"
                if code in (401, 403):
                    raise _Fatal(f"the caster refused the credentials ({code} "
                                 f"{client.status.get('description', '')}) for mountpoint {src.mount!r}")
                if code == 404:
                    raise _Fatal(f"mountpoint {src.mount!r} not found on the caster (404)")
                raise ConnectionError(text)
            wake.clear()
            try:
                await with_timeout(wake.wait(), 0.5)
            except asyncio.TimeoutError:
                pass
    finally:
        client.stop()


async def _tcp_chunks(src: CorrectionSource, position):
    reader, writer = await with_timeout(asyncio.open_connection(src.host, src.port), 5.0)
    try:
        while True:
            data = await with_timeout(reader.read(4096), NTRIP_TIMEOUT_S)
            if not data:
                raise ConnectionError("the base station closed the connection")
            yield data
    finally:
        writer.close()


async def _serial_chunks(src: CorrectionSource, position):
    import serial  # pyserial

    if not os.path.exists(src.path):
        raise _Fatal(f"serial device {src.path} does not exist")
    try:
        port = serial.Serial(src.path, src.baud, timeout=0.2)
    except (serial.SerialException, OSError) as exc:
        raise _Fatal(f"serial device {src.path} cannot be opened: {exc}") from None
    loop = asyncio.get_running_loop()
    chunks: asyncio.Queue = asyncio.Queue()
    stop = threading.Event()

    def reader() -> None:
        while not stop.is_set():
            try:
                data = port.read(4096)
            except (serial.SerialException, OSError) as exc:
                loop.call_soon_threadsafe(chunks.put_nowait, exc)
                return
            if data:
                loop.call_soon_threadsafe(chunks.put_nowait, data)

    threading.Thread(target=reader, name=f"rtk-serial-{src.path}", daemon=True).start()
    try:
        while True:
            item = await with_timeout(chunks.get(), NTRIP_TIMEOUT_S)
            if isinstance(item, Exception):
                raise ConnectionError(f"serial device {src.path}: {item}")
            yield item
    finally:
        stop.set()
        port.close()


def epochs_of(data: bytes) -> list[bytes]:
    """Recorded RTCM cut into epochs: each ends with an MSM frame whose multiple-message bit is 0."""
    framer, out, cur = RtcmFramer(), [], b""
    for f in framer.feed(data):
        cur += f.raw
        if 1071 <= f.msg_type <= 1127 and _msm_last(f.raw):
            out.append(cur)
            cur = b""
    if cur:
        out.append(cur)
    return out


def _msm_last(raw: bytes) -> bool:
    """The MSM multiple-message bit (DF393) is 0: this frame closes its epoch."""
    # header: DF002 12 bits, DF003 12, DF004 (or GLONASS DF416+DF034) 30 bits, then DF393
    bit = 12 + 12 + 30
    byte, off = 3 + bit // 8, bit % 8
    return not (raw[byte] >> (7 - off)) & 1


async def _file_chunks(src: CorrectionSource, position):
    try:
        with open(src.path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise _Fatal(f"corrections file {src.path}: {exc.strerror}") from None
    epochs = epochs_of(data)
    if not epochs:
        raise _Fatal(f"corrections file {src.path} holds no valid RTCM 3 frame")
    while True:
        for e in epochs:
            yield e
            await asyncio.sleep(1.0)


SOURCES = {"ntrip": _ntrip_chunks, "tcp": _tcp_chunks, "serial": _serial_chunks, "file": _file_chunks}


# --------------------------------------------------------------------------- the feed
class CorrectionsFeed:
    """Reads one source for as long as it runs, reconnecting with back-off, and hands every
    batch of valid frames (at most :data:`MAX_SEND` bytes) to ``send``."""

    def __init__(self, source: CorrectionSource, send: Callable[[bytes], Awaitable[None]],
                 position: Callable[[], tuple] = lambda: (0.0, 0.0, 0.0),
                 event: Callable[..., None] = lambda kind, **f: None):
        self.source, self.send, self.position, self.event = source, send, position, event
        self.stats = CorrectionsStats(source.text)
        self.framer = RtcmFramer()
        self.fatal: str | None = None
        self.first = asyncio.Event()   # set at the first valid frame, or at a fatal error
        self._backoff = 0
        self._last_stats = -float("inf")

    async def run(self) -> None:
        while True:
            try:
                async for chunk in SOURCES[self.source.kind](self.source, self.position):
                    if not self.stats.connected:
                        self.stats.connected = True
                        self._backoff = 0
                        self.event("rtk_connected", source=self.source.text)
                    await self._take(chunk)
            except asyncio.CancelledError:
                raise
            except _Fatal as exc:
                self._failed(str(exc), fatal=True)
            except (OSError, ConnectionError, asyncio.TimeoutError, EOFError) as exc:
                self._failed(str(exc) or type(exc).__name__, fatal=False)
            wait = BACKOFF_S[min(self._backoff, len(BACKOFF_S) - 1)]
            self._backoff += 1
            self.stats.reconnects += 1
            await asyncio.sleep(wait)

    def _failed(self, why: str, fatal: bool) -> None:
        was = self.stats.connected
        self.stats.connected = False
        self.stats.last_error = why
        if fatal:
            self.fatal = why
        if fatal or self.stats.frames == 0:
            self.first.set()  # wait_first() answers at once: the source failed before giving anything
        if was or self.stats.reconnects == 0 or fatal:
            # before the first frame the caller says what failed (wait_first); in flight it is a warning
            log.log(logging.WARNING if self.stats.frames else logging.INFO,"RTK corrections %s: %s%s", self.source.text, why, "" if fatal else "; reconnecting")
            self.event("rtk_lost" if was else "rtk_error", source=self.source.text, error=why, fatal=fatal)

    async def _take(self, chunk: bytes | int) -> None:
        if isinstance(chunk, int):  # the source's own parser dropped this many broken frames
            self.stats.frames_bad += chunk
            self.event("rtk_bad_frames", source=self.source.text, dropped=chunk, total=self.stats.frames_bad)
            return
        bad = self.framer.frames_bad
        frames = self.framer.feed(chunk)
        if self.framer.frames_bad > bad:
            self.stats.frames_bad += self.framer.frames_bad - bad
            self.event("rtk_bad_frames", source=self.source.text, dropped=self.framer.frames_bad - bad,
                       total=self.stats.frames_bad)
        now = time.monotonic()
        batch = b""
        for f in frames:
            self.stats.add(f, now)
            if len(f.raw) > MAX_SEND:
                self.stats.send_failures += 1
                continue  # longer than GPS_RTCM_DATA can carry (4 x 180 bytes)
            if len(batch) + len(f.raw) > MAX_SEND:
                await self.send(batch)
                batch = b""
            batch += f.raw
        if batch:
            await self.send(batch)
        if frames:
            self.fatal = None
            self.first.set()
            if now - self._last_stats >= STATS_EVERY_S:  # the log keeps the feed's figures as it goes
                self._last_stats = now
                self.event("rtk_stats", **self.stats.to_dict(now))

    async def wait_first(self, timeout: float) -> str | None:
        """Wait for the first valid frame.  None when corrections flow, else why not (one line)."""
        try:
            await with_timeout(self.first.wait(), timeout)
        except asyncio.TimeoutError:
            why = self.stats.last_error or "no RTCM frame arrived"
            return f"RTK corrections {self.source.text}: nothing usable within {timeout:.0f} s ({why})"
        if self.fatal:
            return f"RTK corrections {self.source.text}: {self.fatal}"
        if self.stats.frames == 0:
            return f"RTK corrections {self.source.text}: {self.stats.last_error or 'no RTCM frame arrived'}"
        return None
