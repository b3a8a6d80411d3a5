"""Parsed MAVLink messages packed anew: as MAVLink 2 or as MAVLink 1, from another system id,
with their ``target_system`` re-addressed, keeping their component id and sequence number.

What a MAVLink 1 link can carry is what MAVLink 1 defines: a message whose id is above 255 or
that the MAVLink 1 dialect lacks has no MAVLink 1 frame, and a message whose extension fields
(added after MAVLink 1: GPS_RAW_INT's h_acc, a mission item's mission_type, ...) are in use
would lose them.  :meth:`Framer.v1` packs neither and says why, so the caller can drop, count
and name it.  Packing is pymavlink's own (``pymavlink.dialects.v10`` / ``v20``: header, CRC with
the message's CRC extra, MAVLink 2's truncation of trailing zeros).
"""

from __future__ import annotations

import functools
import re
import struct

from pymavlink.dialects.v10 import ardupilotmega as _v1
from pymavlink.dialects.v20 import ardupilotmega as _v2

MAGIC_V1 = _v1.PROTOCOL_MARKER_V1   # 0xFE: the first byte of a MAVLink 1 frame
MAGIC_V2 = _v2.PROTOCOL_MARKER_V2   # 0xFD: ... of a MAVLink 2 frame
V1_CLASSES = _v1.mavlink_map        # msgid -> the MAVLink 1 message class


def frame_version(data: bytes) -> int | None:
    """1 or 2 from a datagram's first byte (the frame's magic), None for anything else."""
    if not data:
        return None
    return 1 if data[0] == MAGIC_V1 else 2 if data[0] == MAGIC_V2 else None


def new_parser() -> _v2.MAVLink:
    """A pymavlink parser of MAVLink 1 and 2 frames (the MAVLink 2 dialect reads both)."""
    p = _v2.MAVLink(None)
    p.robust_parsing = True
    return p


class Framer:
    """Packs parsed messages (``pymavlink`` MAVLink 2 dialect objects) into frames."""

    def __init__(self) -> None:
        self._mav1 = _v1.MAVLink(None)
        self._mav2 = _v2.MAVLink(None)

    @staticmethod
    def _readdress(m, target: tuple[int, int] | None) -> None:
        if target is not None and getattr(m, "target_system", None) == target[0]:
            m.target_system = target[1]

    def v2(self, m, src_sysid: int, target: tuple[int, int] | None = None, signing=None) -> bytes:
        """``m`` as a MAVLink 2 frame from system ``src_sysid``; ``target`` (from, to): a
        target_system of ``from`` becomes ``to``.  ``signing``: a pymavlink ``MAVLinkSigning``
        state to sign with (None: unsigned)."""
        self._readdress(m, target)
        mav = self._mav2
        mav.seq, mav.srcSystem, mav.srcComponent = m.get_seq(), src_sysid, m.get_srcComponent()
        if signing is not None:
            mav.signing = signing
            try:
                return m.pack(mav)
            finally:
                mav.signing = _v2.MAVLinkSigning()
        return m.pack(mav)

    def v1(self, m, src_sysid: int, target: tuple[int, int] | None = None, *,
           drop_extensions: bool = False) -> bytes | str:
        """``m`` as a MAVLink 1 frame from system ``src_sysid`` (``target`` as for :meth:`v2`),
        or, when MAVLink 1 cannot carry it, the reason in words.  ``drop_extensions``: leave
        extension fields out whatever their values, as a MAVLink 1 autopilot sends its own
        messages (ArduPilot's GPS_RAW_INT without h_acc)."""
        cls = V1_CLASSES.get(m.get_msgId())
        if cls is None:
            return f"{m.get_type()} (id {m.get_msgId()}) does not exist in MAVLink 1"
        base = cls.fieldnames
        extra = [] if drop_extensions else [f for f in m.fieldnames if f not in base]
        used = [f for f in extra if _in_use(getattr(m, f))]
        if used:
            return f"{m.get_type()}: extension field(s) {', '.join(used)} in use, which MAVLink 1 cannot carry"
        payload = bytearray(_payload(m).ljust(cls.unpacker.size, b"\0")[:cls.unpacker.size])
        at = target_offset(cls)
        if target is not None and at is not None and payload[at] == target[0]:
            payload[at] = target[1]
        header = _v1.MAVLink_header(m.get_msgId(), mlen=len(payload), seq=m.get_seq(), srcSystem=src_sysid,
                                    srcComponent=m.get_srcComponent()).pack()
        crc = _v1.x25crc(header[1:] + payload)
        crc.accumulate(struct.pack("B", cls.crc_extra))
        return header + bytes(payload) + struct.pack("<H", crc.crc)


def _payload(m) -> bytes:
    """The payload bytes of a parsed message, as its frame carried them (MAVLink 2: trailing zeros
    truncated)."""
    buf = bytes(m.get_msgbuf())
    start = 6 if buf[0] == MAGIC_V1 else 10
    return buf[start:start + buf[1]]


@functools.lru_cache(maxsize=None)
def target_offset(cls) -> int | None:
    """Byte offset of ``target_system`` in a message class's payload (fields in wire order), or
    None when it has none."""
    if "target_system" not in cls.ordered_fieldnames:
        return None
    fmt = cls.unpacker.format
    fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
    tokens = re.findall(r"\d*[a-zA-Z?]", fmt.lstrip("<>=!@"))  # one per field, in wire order
    offset = 0
    for name, token in zip(cls.ordered_fieldnames, tokens):
        if name == "target_system":
            return offset
        offset += struct.calcsize("<" + token)
    return None


def _in_use(value) -> bool:
    """Whether an extension field's value differs from the zero a MAVLink 1 sender implies."""
    if isinstance(value, (bytes, str)):
        return any(c not in ("\x00", 0) for c in value)
    if isinstance(value, (list, tuple)):
        return any(_in_use(v) for v in value)
    return value != 0
