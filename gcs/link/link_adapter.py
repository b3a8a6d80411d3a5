"""The link adapter: one per UDP vehicle connection, between the vehicle's address and MAVSDK on
the loopback.  It makes every vehicle what MAVSDK can fly, and logs the wire.

* **Identity.** MAVSDK tells systems apart by their system id; stock 3DR Solos all answer as
  system id 1 (changing SYSID_THISMAV breaks the Solo's controller link).  Each vehicle has a
  fleet-unique *link id* inside the GCS (:class:`gcs.link.fleet_file.FleetVehicle`: ``sysid``) and
  keeps its own on the wire (``wire_sysid``): toward MAVSDK its frames come from the link id,
  toward the vehicle a ``target_system`` of the link id becomes its own id again.  Frames from
  any other system heard on a vehicle's link are not passed on (MAVSDK would take them for the
  fleet's vehicle of that id): counted, and named once in the events (``unknown_system``); nor
  do they move where the link sends.  On a ``udpin`` link the vehicle is where its own frames
  come from, and stays there while that address is alive: frames with its id from another
  address meanwhile are an impostor's (dropped, ``link_impostor``).
* **MAVLink version.** MAVSDK speaks MAVLink 2 only.  Toward a MAVLink 1 vehicle (``mavlink:
  1``, or ``auto`` once the vehicle's frames say 1) every frame MAVSDK sends is re-framed as
  MAVLink 1; one MAVLink 1 cannot carry (an id above 255, extension fields in use) is dropped,
  counted per message and named once in the events (``link_dropped``).  The vehicle's MAVLink 1
  frames reach MAVSDK as MAVLink 2.  Nothing but MAVLink 1 goes to a MAVLink 1 vehicle.
* **Network.** ``interface`` binds the vehicle's socket to one network interface
  (SO_BINDTODEVICE), so three Solos behind three controllers' Wi-Fi, all 10.1.1.10, are three
  sockets on three adapters.
* **Signing** (a vehicle with a ``key``: :mod:`gcs.link.signing_keys`).  MAVSDK cannot sign
  (MAVSDK#1060), so the adapter signs every frame it sends to the vehicle (MAVLink 2 signing,
  pymavlink's), and :meth:`LinkAdapter.install_key` sends the vehicle SETUP_SIGNING (signed,
  never logged).  Once the vehicle's own frames come signed with the key, the link is strict:
  unsigned or wrongly signed packets on it are dropped, counted, and named once per source
  address in the events (``link_unsigned``).  Nothing signs over MAVLink 1.
* **The tlog** (optional): every packet both ways, as it crossed the vehicle's wire, in the
  standard ``.tlog`` format (an 8-byte big-endian timestamp in microseconds since the Unix
  epoch, then the frame), which pymavlink, MAVExplorer, UAV Log Viewer and QGroundControl
  replay.  MAVSDK gives no copy of what it sends, so the wire is the only place to take it.
* **Link health**: packets each way, sequence gaps in what the vehicle sends (packets lost on
  the way here), frames that did not parse, the round trip (the adapter's own TIMESYNC, once a
  second, answered by the firmware and not passed to MAVSDK), and the radio's RADIO_STATUS
  where a radio on the link sends it (its RSSI, noise and receive errors both ends: what can be
  seen of losses toward the vehicle).

Frames are split and re-framed as bytes (:mod:`wire.frames`: headers read and CRCs checked,
payloads not decoded, what a frame carries untouched), signed links too: pymavlink's
``check_signature`` and ``sign_packet`` work on the frame's bytes (:mod:`wire.signing`).  A leg whose vehicle needs nothing adapted
(its own id is its link id, MAVLink 2, unsigned) forwards datagrams unchanged once split (to
see who sent them).  Everything runs on one daemon thread that waits at most :data:`POLL_S` for
a datagram, so the adapter adds no more than a loopback hop.  Connections that are not UDP (serial, TCP) are not adapted:
:meth:`LinkAdapter.add` returns None for them.
"""

from __future__ import annotations

import logging
import selectors
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as _v2

from wire.frames import Frame, split, to_v1, to_v2
from wire.reframe import new_parser
from wire.signing import ACCEPT_UNSIGNED, accepts, signing_timestamp

from .adapter_leg import Leg, parse_udp

log = logging.getLogger("gcs.link")

POLL_S = 0.2          # s the adapter thread waits for a datagram before it looks at its stop flag
TIMESYNC_S = 1.0      # s between the adapter's round-trip probes (TIMESYNC) to each vehicle
ADDRESS_STALE_S = 3.0  # s a udpin vehicle's address must be silent before another may take its place
RTT_KEEP = 120        # round trips kept per vehicle (the median and the latest are reported)
FLUSH_S = 1.0         # s between flushes of the tlog files
MAX_DATAGRAM = 65535
TIMESYNC_ID = _v2.MAVLINK_MSG_ID_TIMESYNC
RADIO_STATUS_ID = _v2.MAVLINK_MSG_ID_RADIO_STATUS
MAVLINK_VERSIONS = ("1", "2", "auto")
_DECODER = _v2.MAVLink(None)  # decodes the few frames whose fields the adapter reads (no signing state)


def _decode(f: Frame):
    """The pymavlink message of one checked frame, or None when it does not decode."""
    try:
        return _DECODER.decode(bytearray(f.buf))
    except Exception:  # noqa: BLE001 - pymavlink raises MAVError (and struct errors) on odd frames
        return None


def _free_loopback_port() -> int:
    """A UDP port on 127.0.0.1 free now: MAVSDK's own (udpin), so the adapter knows its one sender."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class LinkAdapter:
    """Adapts (and logs) the UDP vehicle connections of one flight; ``start()`` after ``add()``ing
    every vehicle, ``stop()`` at the end (closes the files; never blocks more than a second).
    ``on_event(kind, fields)`` hears what the adapter decides (a message dropped, a version
    heard), from its own thread."""

    def __init__(self, folder: Path | None, on_event: Callable[[str, dict], None] | None = None):
        self.folder = Path(folder) if folder is not None else None
        self.on_event = on_event
        self.legs: list[Leg] = []
        self._sel = selectors.DefaultSelector()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def add(self, name: str, sysid: int, url: str, *, wire_sysid: int | None = None, mavlink: str = "2",
            interface: str | None = None, key: bytes | None = None, gcs_sysid: int = 255) -> str | None:
        """Adapt one vehicle connection (``sysid``: its link id; ``wire_sysid``: its own, by
        default the same; ``key``: sign its link with it); the URL MAVSDK is to use instead, or
        None when the connection is not UDP (it is then used as it is).  OSError if the fleet file's port cannot be bound or the
        interface not used (the caller names it, as for MAVSDK's own bind)."""
        parsed = parse_udp(url)
        if parsed is None:
            return None
        if mavlink not in MAVLINK_VERSIONS:
            raise ValueError(f"mavlink must be one of {', '.join(MAVLINK_VERSIONS)}, not {mavlink!r}")
        kind, host, port = parsed
        vs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if interface:
                vs.setsockopt(socket.SOL_SOCKET, socket.SO_BINDTODEVICE, interface.encode() + b"\0")
            if kind == "udpin":
                vs.bind((host, port))
                vehicle_addr = None
            else:
                vs.bind(("0.0.0.0", 0))
                vehicle_addr = (socket.gethostbyname(host), port)
            gs.bind(("127.0.0.1", 0))
            mavsdk_port = _free_loopback_port()
        except OSError:
            vs.close()
            gs.close()
            raise
        out = path = None
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            path = self.folder / f"vehicle-{sysid}.tlog"
            out = open(path, "wb", buffering=1 << 16)
        leg = Leg(name, url, sysid, sysid if wire_sysid is None else wire_sysid, mavlink, vs, gs, vehicle_addr,
                   kind == "udpin", out, path, mavsdk_addr=("127.0.0.1", mavsdk_port))
        leg.parsers["in"] = new_parser()  # its signing state checks the vehicle's signatures
        if key is not None:
            leg.key, leg.gcs_sysid = key, gcs_sysid
            out_sig = leg.sign_out = _v2.MAVLinkSigning()
            out_sig.secret_key, out_sig.sign_outgoing = key, True
            out_sig.link_id, out_sig.timestamp = len(self.legs) % 256, signing_timestamp()
            in_sig = leg.parsers["in"].signing
            in_sig.secret_key, in_sig.timestamp = key, signing_timestamp()
            # unsigned frames pass until the vehicle is seen to sign: then only a radio's own
            in_sig.allow_unsigned_callback = lambda _mav, msg_id, leg=leg: (not leg.vehicle_signs
                                                                           or msg_id in ACCEPT_UNSIGNED)
        vs.setblocking(False)
        gs.setblocking(False)
        self._sel.register(vs, selectors.EVENT_READ, (leg, "in"))
        self._sel.register(gs, selectors.EVENT_READ, (leg, "out"))
        self.legs.append(leg)
        return f"udpin://127.0.0.1:{mavsdk_port}"

    def start(self) -> None:
        if self.legs and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="link-adapter", daemon=True)
            self._thread.start()

    def install_key(self, name: str) -> bool:
        """Send the vehicle of that name SETUP_SIGNING with its key (signed with it, as a vehicle
        that holds the key already requires; never written to the tlog).  False when it has no
        key, speaks MAVLink 1, or has not been heard (nowhere to send)."""
        for leg in self.legs:
            if leg.name != name or not leg.signs or leg.vehicle_addr is None:
                continue
            mav = _v2.MAVLink(None, srcSystem=leg.gcs_sysid, srcComponent=190)
            mav.signing = leg.signing()
            msg = _v2.MAVLink_setup_signing_message(leg.wire_sysid, 1, leg.key, signing_timestamp())
            leg.vehicle_sock.sendto(msg.pack(mav), leg.vehicle_addr)
            leg.packets_out += 1
            return True
        return False

    def vehicle_signs(self, name: str) -> bool:
        """Whether the vehicle of that name signs its frames with its key."""
        return any(leg.vehicle_signs for leg in self.legs if leg.name == name)

    def speaks_v1(self, name: str) -> bool:
        """Whether only MAVLink 1 goes to the vehicle of that name."""
        return any(leg.speaks_v1 for leg in self.legs if leg.name == name)

    def health(self) -> dict[str, dict]:
        """Per vehicle name: packets each way, lost, unparsable, dropped, the version heard."""
        return {leg.name: leg.health() for leg in self.legs}

    def _event(self, kind: str, **fields) -> None:
        if self.on_event is not None:
            try:
                self.on_event(kind, fields)
            except Exception:  # noqa: BLE001 - a listener's fault must not stop the link
                log.exception("link adapter event listener failed")

    def _run(self) -> None:
        last_flush = last_sync = time.monotonic()
        while not self._stop.is_set():
            for key, _ in self._sel.select(POLL_S):
                leg, direction = key.data
                try:
                    self._pump(leg, direction, key.fileobj)
                except OSError as exc:  # a send to a vehicle gone away: the link's own watch sees it
                    log.debug("%s: adapter %s: %s", leg.name, direction, exc)
            now = time.monotonic()
            if now - last_sync >= TIMESYNC_S:
                last_sync = now
                for leg in self.legs:
                    try:
                        self._timesync(leg, now)
                    except OSError as exc:
                        log.debug("%s: timesync: %s", leg.name, exc)
            if now - last_flush >= FLUSH_S:
                last_flush = now
                for leg in self.legs:
                    if leg.out is not None:
                        leg.out.flush()

    def _pump(self, leg: Leg, direction: str, sock: socket.socket) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                return
            if direction == "in":
                self._from_vehicle(leg, data, addr)
            elif addr != leg.mavsdk_addr:  # another program on this machine: never passed to the vehicle
                key = f"{addr[0]}:{addr[1]}"
                if key not in leg.stray_gcs:
                    self._event("link_stray_gcs", vehicle=leg.name, source=key)
                leg.stray_gcs[key] = leg.stray_gcs.get(key, 0) + 1
            else:
                self._to_vehicle(leg, data)

    # -- the round trip ------------------------------------------------------------------------
    def _timesync(self, leg: Leg, now: float) -> None:
        """Send the vehicle a TIMESYNC request (tc1 0, ts1 a unique stamp) as the GCS, framed and
        signed as everything to it; its answer (tc1 set, the same ts1) gives the round trip."""
        if leg.vehicle_addr is None or leg.heard_version is None:
            return
        ts1 = time.monotonic_ns()
        leg.timesync_sent = {k: v for k, v in leg.timesync_sent.items() if now - v < 10.0}
        leg.timesync_sent[ts1] = now
        mav = _v2.MAVLink(None, srcSystem=leg.gcs_sysid, srcComponent=190)
        msg = _v2.MAVLink_timesync_message(0, ts1)
        msg.pack(mav)  # sets the header fields the framer reads
        buf = leg.framer.v1(msg, leg.gcs_sysid) if leg.speaks_v1 else leg.framer.v2(msg, leg.gcs_sysid,
                                                                                     signing=leg.signing())
        if isinstance(buf, bytes):
            leg.vehicle_sock.sendto(buf, leg.vehicle_addr)
            leg.packets_out += 1
            self._log(leg, [buf])

    def _own_answer(self, leg: Leg, f: Frame) -> bool:
        """Whether frame ``f`` answers the adapter's own probe (then it is taken, not passed on)."""
        if f.msgid != TIMESYNC_ID or not leg.timesync_sent:
            return False
        m = _decode(f)
        if m is None or m.tc1 == 0 or m.ts1 not in leg.timesync_sent:
            return False
        leg.rtts.append(time.monotonic() - leg.timesync_sent.pop(m.ts1))
        del leg.rtts[:-RTT_KEEP]
        return True

    # -- vehicle -> MAVSDK ----------------------------------------------------------------------
    def _from_vehicle(self, leg: Leg, data: bytes, addr: tuple) -> None:
        frames = self._frames_in(leg, data, addr)
        self._log(leg, [f.buf for f in frames])
        for f in frames:
            if f.msgid == RADIO_STATUS_ID:  # the link's radio (SiK: system 51), whoever it answers as
                m = _decode(f)
                if m is not None:
                    leg.radio = {k: int(getattr(m, k)) for k in ("rssi", "remrssi", "noise", "remnoise", "rxerrors",
                                                                 "fixed", "txbuf")}
        own = [f for f in frames if f.sysid == leg.wire_sysid and not self._own_answer(leg, f)]
        strangers = [f for f in frames if f.sysid != leg.wire_sysid and f.msgid != RADIO_STATUS_ID]
        if strangers:
            self._foreign(leg, strangers, addr)
        if not own:
            return
        if leg.learn and not self._learn(leg, addr, len(own)):
            return
        version = own[-1].version
        if version != leg.heard_version:
            first = leg.heard_version is None
            leg.heard_version = version
            self._event("link_version", vehicle=leg.name, url=leg.url, mavlink=version, first=first,
                        configured=leg.mavlink)
        if leg.mavsdk_addr is None:
            return
        if leg.passthrough:
            out = data if len(own) == len(frames) else b"".join(f.buf for f in own)
        else:
            out = b"".join(b for b in (to_v2(f, leg.link_sysid) for f in own) if b is not None)
        if out:
            leg.gcs_sock.sendto(out, leg.mavsdk_addr)

    def _frames_in(self, leg: Leg, data: bytes, addr: tuple) -> list[Frame]:
        """The good frames of a datagram from the vehicle's side, counted (packets, sequence
        gaps, bad).  On a signed link pymavlink's parser checks the signatures: unsigned or
        wrongly signed frames are dropped once the vehicle signs, counted, and their source named."""
        frames, bad = split(data)
        leg.bad += bad
        if leg.key is not None:
            parser = leg.parsers["in"]
            sig = parser.signing
            before = (sig.reject_count, sig.goodsig_count)
            frames = [f for f in frames if accepts(parser, f)]
            rejected, good = sig.reject_count - before[0], sig.goodsig_count - before[1]
            if good and not leg.vehicle_signs:
                leg.vehicle_signs = True
                self._event("link_signed", vehicle=leg.name, url=leg.url)
            if rejected:
                leg.unsigned += rejected
                source = f"{addr[0]}:{addr[1]}"
                if source not in leg.unsigned_from:
                    leg.unsigned_from.add(source)
                    log.warning("%s: dropping unsigned or wrongly signed packets from %s", leg.name, source)
                    self._event("link_unsigned", vehicle=leg.name, url=leg.url, source=source)
        for f in frames:
            leg.packets_in += 1
            comp = (f.sysid, f.compid)
            last = leg.last_seq.get(comp)
            if last is not None:
                leg.lost_in += (f.seq - last - 1) % 256
            leg.last_seq[comp] = f.seq
        return frames

    def _learn(self, leg: Leg, addr: tuple, n: int) -> bool:
        """udpin: the vehicle is where its own frames come from.  Once heard at one address, frames
        with its id from another are not its own while that address is alive (a stranger
        spoofing it, or another fleet's vehicle): dropped, counted and named once
        (``link_impostor``); after ADDRESS_STALE_S of silence a new address is taken (a rebooted
        vehicle, a new DHCP lease).  False: drop these frames."""
        now = time.monotonic()
        if leg.vehicle_addr is None or addr == leg.vehicle_addr or now - leg.addr_heard > ADDRESS_STALE_S:
            if leg.vehicle_addr is not None and addr != leg.vehicle_addr:
                self._event("link_moved", vehicle=leg.name, url=leg.url, source=f"{addr[0]}:{addr[1]}",
                            was=f"{leg.vehicle_addr[0]}:{leg.vehicle_addr[1]}")
            leg.vehicle_addr, leg.addr_heard = addr, now
            return True
        source = f"{addr[0]}:{addr[1]}"
        leg.impostors[source] = leg.impostors.get(source, 0) + n
        if leg.impostors[source] == n:
            log.warning("%s: frames with its system id %d from %s while it is at %s:%d: not passed on", leg.name,
                        leg.wire_sysid, source, *leg.vehicle_addr)
            self._event("link_impostor", vehicle=leg.name, url=leg.url, source=source,
                        vehicle_at=f"{leg.vehicle_addr[0]}:{leg.vehicle_addr[1]}")
        return False

    def _foreign(self, leg: Leg, frames: list[Frame], addr: tuple) -> None:
        """Frames from another system on a vehicle's link never reach MAVSDK: there they could
        pass for another vehicle of the fleet (stock Solos all answer as 1).  Counted per system
        id; the first of each named in the events (``unknown_system``)."""
        for f in frames:
            sid = f.sysid
            leg.foreign[sid] = leg.foreign.get(sid, 0) + 1
            if leg.foreign[sid] == 1:
                log.warning("%s: ignoring system %d heard on its link (from %s:%d): not the vehicle's own id %d",
                            leg.name, sid, addr[0], addr[1], leg.wire_sysid)
                self._event("unknown_system", sysid=sid, vehicle=leg.name, url=leg.url, source=f"{addr[0]}:{addr[1]}",
                            expected=leg.wire_sysid)

    # -- MAVSDK -> vehicle ----------------------------------------------------------------------
    def _to_vehicle(self, leg: Leg, data: bytes) -> None:
        if leg.vehicle_addr is None:
            return
        if leg.signs:  # pymavlink signs: it packs from the decoded message
            self._to_signed_vehicle(leg, data)
            return
        frames, bad = split(data)
        leg.bad += bad
        if leg.passthrough:
            leg.vehicle_sock.sendto(data, leg.vehicle_addr)
            leg.packets_out += len(frames)
            self._log(leg, [f.buf for f in frames])
            return
        out = []
        target = (leg.link_sysid, leg.wire_sysid)
        for f in frames:
            buf = to_v1(f, f.sysid, target) if leg.speaks_v1 else to_v2(f, f.sysid, target)
            if buf is None:
                self._not_sent(leg, f)
                continue
            out.append(buf)
        self._send(leg, out)

    def _to_signed_vehicle(self, leg: Leg, data: bytes) -> None:
        frames, bad = split(data)
        leg.bad += bad
        target = (leg.link_sysid, leg.wire_sysid)
        signing = leg.signing()
        out = []
        for f in frames:
            buf = to_v2(f, f.sysid, target, signing=signing)
            if buf is None:
                self._not_sent(leg, f)
                continue
            out.append(buf)
        self._send(leg, out)

    def _not_sent(self, leg: Leg, f: Frame) -> None:
        """A frame from MAVSDK the vehicle's link cannot carry: dropped, counted, named once."""
        m = _decode(f)
        name = m.get_type() if m is not None else f"message id {f.msgid}"
        reason = leg.framer.v1(m, f.sysid) if m is not None and leg.speaks_v1 else f"{name}: not in this dialect"
        if not isinstance(reason, str):
            reason = f"{name}: not framed"
        leg.dropped[name] = leg.dropped.get(name, 0) + 1
        if leg.dropped[name] == 1:
            log.info("%s: not sent (MAVLink 1 link): %s", leg.name, reason)
            self._event("link_dropped", vehicle=leg.name, url=leg.url, message=name, reason=reason)

    def _send(self, leg: Leg, frames: list[bytes]) -> None:
        if frames:
            leg.vehicle_sock.sendto(b"".join(frames), leg.vehicle_addr)
            leg.packets_out += len(frames)
            self._log(leg, frames)  # the tlog holds what crossed the wire: the re-framed packets

    # -- the tlog ---------------------------------------------------------------------------------
    @staticmethod
    def _log(leg: Leg, frames: list[bytes]) -> None:
        if leg.out is None or not frames:
            return
        stamp = struct.pack(">Q", int(time.time() * 1e6))
        for f in frames:
            leg.out.write(stamp + f)
            leg.packets += 1

    def stop(self, timeout: float = 1.0) -> dict[str, dict]:
        """Stop adapting, close the files; per vehicle name: the tlog's path (None without a
        tlog), packet counts and link health."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                log.error("the link adapter did not stop within %.1f s; its files are closed under it", timeout)
        out = {}
        for leg in self.legs:
            for s in (leg.vehicle_sock, leg.gcs_sock):
                try:
                    self._sel.unregister(s)
                except (KeyError, ValueError):
                    pass
                s.close()
            if leg.out is not None:
                leg.out.close()
            out[leg.name] = {"path": str(leg.path) if leg.path else None, "packets": leg.packets, "bad": leg.bad,
                             **leg.health()}
        self._sel.close()
        return out
