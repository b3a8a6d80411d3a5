"""One vehicle connection of the link adapter (:mod:`gcs.link.link_adapter`): its two sockets
(toward the vehicle, toward MAVSDK on the loopback), who it is on each side (its fleet-unique
link id toward MAVSDK, its own system id on its wire), the MAVLink version it speaks, its
signing, and what has been counted on it (its link health: packets, losses, round trips, the
radio's RADIO_STATUS).  Times are ``time.monotonic()`` seconds; round trips in seconds, reported
in milliseconds.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field
from pathlib import Path

from wire.reframe import Framer
from wire.signing import signing_timestamp


@dataclass
class Leg:
    """One adapted vehicle connection."""

    name: str
    url: str
    link_sysid: int                      # the vehicle's id toward MAVSDK (fleet-unique)
    wire_sysid: int                      # its own id on its wire
    mavlink: str                         # "1", "2" or "auto"
    vehicle_sock: socket.socket          # towards the vehicle (bound to the fleet file's port for udpin)
    gcs_sock: socket.socket              # towards MAVSDK on the loopback
    vehicle_addr: tuple | None           # where the vehicle is (udpout: given; udpin: learned)
    learn: bool                          # udpin: the vehicle is wherever it last sent from
    out: object | None                   # the open .tlog file, or None
    path: Path | None
    mavsdk_addr: tuple | None = None     # MAVSDK's socket: its udpin port on the loopback (the only sender taken)
    parsers: dict = field(default_factory=dict)
    framer: Framer = field(default_factory=Framer)
    heard_version: int | None = None     # the MAVLink version of the vehicle's frames
    packets: int = 0                     # both ways, as logged
    packets_in: int = 0
    packets_out: int = 0
    bad: int = 0
    lost_in: int = 0                     # sequence gaps in the vehicle's frames
    last_seq: dict = field(default_factory=dict)  # (system, component) -> last sequence number
    dropped: dict = field(default_factory=dict)   # message name -> count (could not go to the vehicle)
    foreign: dict = field(default_factory=dict)   # system id -> frames from another system on this link
    key: bytes | None = None                     # its signing key (never logged)
    gcs_sysid: int = 255
    sign_out: object | None = None               # pymavlink MAVLinkSigning of what goes to the vehicle
    vehicle_signs: bool = False                  # its frames came signed with the key: the link is strict
    unsigned: int = 0                            # packets dropped: unsigned or wrongly signed
    unsigned_from: set = field(default_factory=set)  # source addresses already named in the events
    timesync_sent: dict = field(default_factory=dict)  # ts1 (ns) -> monotonic s it was sent
    rtts: list = field(default_factory=list)     # s, the latest RTT_KEEP round trips
    radio: dict | None = None                    # the last RADIO_STATUS heard on the link
    addr_heard: float = -1e9                     # monotonic s the vehicle's own frames last came from vehicle_addr
    impostors: dict = field(default_factory=dict)  # "host:port" -> frames claiming the vehicle's id from elsewhere
    stray_gcs: dict = field(default_factory=dict)  # "host:port" -> datagrams on the MAVSDK side not from MAVSDK

    @property
    def speaks_v1(self) -> bool:
        """Whether only MAVLink 1 may go to this vehicle (said, or heard under ``auto``; before
        anything is heard under ``auto``, MAVLink 1, which every MAVLink vehicle reads)."""
        return self.mavlink == "1" or (self.mavlink == "auto" and self.heard_version != 2)

    @property
    def passthrough(self) -> bool:
        """Whether frames cross unchanged (nothing to re-address or re-frame)."""
        return self.link_sysid == self.wire_sysid and not self.speaks_v1 and not self.signs

    def signing(self):
        """The signing state for the next frames to the vehicle, its timestamp brought up to now
        (a vehicle refuses a new stream more than a minute behind its own clock; ArduPilot's runs
        a minute ahead of the key's initial timestamp), or None when nothing is signed."""
        if not self.signs:
            return None
        self.sign_out.timestamp = max(self.sign_out.timestamp, signing_timestamp())
        return self.sign_out

    @property
    def signs(self) -> bool:
        """Whether what goes to the vehicle is signed (a key, and a MAVLink 2 link)."""
        return self.key is not None and not self.speaks_v1

    def signing_state(self) -> str | None:
        if self.key is None:
            return None
        if self.speaks_v1:
            return "unsigned: MAVLink 1 cannot sign"
        return "signed both ways" if self.vehicle_signs else "signing to it; it does not sign yet"

    def health(self) -> dict:
        rtts = sorted(self.rtts)
        seen = self.packets_in + self.lost_in
        return {"packets_in": self.packets_in, "packets_out": self.packets_out, "lost_in": self.lost_in,
                "lost_in_pct": round(100.0 * self.lost_in / seen, 2) if seen else None,
                "bad": self.bad, "dropped": dict(self.dropped), "foreign": dict(self.foreign),
                "mavlink_heard": self.heard_version, "signing": self.signing_state(), "unsigned_dropped": self.unsigned,
                "rtt_ms": round(self.rtts[-1] * 1000, 1) if self.rtts else None,
                "rtt_p50_ms": round(rtts[len(rtts) // 2] * 1000, 1) if rtts else None,
                "rtt_samples": len(rtts), "radio": self.radio, "impostors": dict(self.impostors),
                "stray_gcs": dict(self.stray_gcs)}


def parse_udp(url: str) -> tuple[str, str, int] | None:
    """('udpin'|'udpout', host, port) of a UDP MAVSDK URL, None for other kinds."""
    kind, sep, rest = url.partition("://")
    if not sep or kind not in ("udpin", "udpout", "udp"):
        return None
    host, _, port = rest.rpartition(":")
    if not port.isdigit():
        return None
    return ("udpin" if kind == "udp" else kind), (host or "0.0.0.0"), int(port)


def interface_exists(name: str) -> bool:
    """Whether this machine has a network interface of that name."""
    return name in {n for _i, n in socket.if_nameindex()}
