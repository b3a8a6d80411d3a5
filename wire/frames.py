"""MAVLink frames handled as bytes: a datagram split into frames, each frame's header read and
its CRC checked, and frames re-framed (MAVLink 1 <-> 2, another system id, ``target_system``
re-addressed) without decoding their payloads.

Why not pymavlink's parser for everything: the link adapter handles every frame of every
vehicle (about 60 a second each way per vehicle), and pymavlink decodes every field of every
frame it frames, byte-slicing as it goes (about 25 us a frame here, most of the adapter's
time).  The adapter needs the header of most frames, and the fields of few (TIMESYNC,
RADIO_STATUS: those it still decodes with pymavlink).  What this module takes from pymavlink is
everything the protocol defines: the message table (ids, MAVLink 1 payload lengths, CRC extras),
the header layouts and the X.25 CRC; signatures are pymavlink's too (:mod:`wire.signing`: its
``check_signature`` and its ``sign_packet``, on the frame's bytes).

Every frame this module packs is byte for byte what :class:`wire.reframe.Framer` packs from the
same message through pymavlink (``tests/test_wire_frames.py``, over every message of the
dialect).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from pymavlink.dialects.v10 import ardupilotmega as _v1
from pymavlink.dialects.v20 import ardupilotmega as _v2

from wire.reframe import V1_CLASSES, target_offset
from wire.signing import sign

MAGIC_V1 = _v1.PROTOCOL_MARKER_V1
MAGIC_V2 = _v2.PROTOCOL_MARKER_V2
HEADER_V1 = _v2.HEADER_LEN_V1        # 6 bytes: magic, len, seq, sysid, compid, msgid
HEADER_V2 = _v2.HEADER_LEN_V2        # 10 bytes: magic, len, incompat, compat, seq, sysid, compid, msgid (3)
SIGNATURE = _v2.MAVLINK_SIGNATURE_BLOCK_LEN
IFLAG_SIGNED = _v2.MAVLINK_IFLAG_SIGNED
V2_CLASSES = _v2.mavlink_map
_CRC = _v2.x25crc
_V1_HEADER = struct.Struct("<BBBBBB")
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_CRC_PACK = struct.Struct("<H")


@dataclass(slots=True)
class Frame:
    """One MAVLink frame as it crossed the wire (``buf``), with its header's fields."""

    buf: bytes
    version: int   # 1 or 2
    seq: int
    sysid: int
    compid: int
    msgid: int
    payload: bytes  # as carried (MAVLink 2: trailing zeros truncated)
    signed: bool


def _crc(header_and_payload: bytes, msgid: int) -> int | None:
    """The frame's X.25 CRC with its message's CRC extra; None for a message the dialect lacks."""
    cls = V2_CLASSES.get(msgid)
    if cls is None:
        return None
    c = _CRC(header_and_payload)
    c.accumulate(bytes((cls.crc_extra,)))
    return c.crc


def split(data: bytes) -> tuple[list[Frame], int]:
    """The frames of a datagram whose CRC checks, and how many bad stretches it held (bytes that
    are no frame, a frame cut short, a wrong CRC, unknown incompat flags), as pymavlink's robust
    parser counts them.  A message id the dialect lacks has no CRC extra: such a frame is kept
    unchecked, as pymavlink keeps it (``MAVLink_unknown``)."""
    frames: list[Frame] = []
    bad, i, n = 0, 0, len(data)
    while i < n:
        magic = data[i]
        if magic != MAGIC_V1 and magic != MAGIC_V2:
            j = i + 1
            while j < n and data[j] != MAGIC_V1 and data[j] != MAGIC_V2:
                j += 1
            bad, i = bad + 1, j
            continue
        if magic == MAGIC_V1:
            if n - i < HEADER_V1 + 2:
                return frames, bad + 1
            plen, seq, sysid, compid, msgid = data[i + 1], data[i + 2], data[i + 3], data[i + 4], data[i + 5]
            hlen, signed, flags = HEADER_V1, False, 0
        else:
            if n - i < HEADER_V2 + 2:
                return frames, bad + 1
            plen, flags = data[i + 1], data[i + 2]
            seq, sysid, compid = data[i + 4], data[i + 5], data[i + 6]
            msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            hlen, signed = HEADER_V2, bool(flags & IFLAG_SIGNED)
        end = i + hlen + plen + 2 + (SIGNATURE if signed else 0)
        if end > n:
            return frames, bad + 1
        buf = data[i:end]
        i = end
        if flags & ~IFLAG_SIGNED:
            bad += 1
            continue
        crc = _crc(buf[1:hlen + plen], msgid)
        if crc is not None and crc != _CRC_PACK.unpack_from(buf, hlen + plen)[0]:
            bad += 1
            continue
        frames.append(Frame(buf, 1 if magic == MAGIC_V1 else 2, seq, sysid, compid, msgid,
                            buf[hlen:hlen + plen], signed))
    return frames, bad


def _readdressed(payload: bytes, cls, target: tuple[int, int] | None) -> bytes:
    """``payload`` with a ``target_system`` of ``target[0]`` set to ``target[1]`` (where the
    message has one and the frame carries it)."""
    if target is None:
        return payload
    at = target_offset(cls)
    if at is None or at >= len(payload) or payload[at] != target[0]:
        return payload
    return payload[:at] + bytes((target[1],)) + payload[at + 1:]


def to_v2(f: Frame, sysid: int, target: tuple[int, int] | None = None, signing=None) -> bytes | None:
    """``f`` as a MAVLink 2 frame from system ``sysid`` (its component and sequence kept;
    ``target`` (from, to) re-addresses ``target_system``), or None for a message the dialect
    lacks (no CRC extra to frame it with).  ``signing``: a pymavlink ``MAVLinkSigning`` to sign
    it with (the SIGNED flag in the header, then pymavlink's signature, which advances the
    state's timestamp), as pymavlink packs it; None: unsigned."""
    cls = V2_CLASSES.get(f.msgid)
    if cls is None:
        return None
    payload = _readdressed(f.payload, cls, target)
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:  # MAVLink 2 truncates trailing zeros (keeps one byte)
        plen -= 1
    flags = 0 if signing is None else IFLAG_SIGNED
    head = _V2_HEADER.pack(MAGIC_V2, plen, flags, 0, f.seq, sysid, f.compid, f.msgid & 0xFFFF, f.msgid >> 16)
    body = head + payload[:plen]
    out = body + _CRC_PACK.pack(_crc(body[1:], f.msgid))
    return out if signing is None else sign(out, signing)


def to_v1(f: Frame, sysid: int, target: tuple[int, int] | None = None) -> bytes | None:
    """``f`` as a MAVLink 1 frame from system ``sysid`` (``target`` as for :func:`to_v2`), or
    None when MAVLink 1 cannot carry it: no MAVLink 1 message of that id, or extension fields in
    use (a MAVLink 2 payload, trailing zeros truncated, longer than the MAVLink 1 one).  The
    caller asks :meth:`wire.reframe.Framer.v1` for the reason in words."""
    cls = V1_CLASSES.get(f.msgid)
    if cls is None:
        return None
    size = cls.unpacker.size
    payload = f.payload
    if len(payload) > size and any(payload[size:]):
        return None
    payload = _readdressed(payload[:size].ljust(size, b"\0"), cls, target)
    body = _V1_HEADER.pack(MAGIC_V1, size, f.seq, sysid, f.compid, f.msgid) + payload
    return body + _CRC_PACK.pack(_crc(body[1:], f.msgid))
