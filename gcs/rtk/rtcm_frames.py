"""RTCM 3 frames out of a byte stream: found, CRC-24Q checked, the broken ones dropped and counted.

A frame is ``0xD3``, 6 reserved bits + a 10-bit payload length, the payload, and a 24-bit
CRC-24Q over all before it (RTCM 10403.3, section 4).  :class:`RtcmFramer` takes bytes as they
come (any chunking) and returns whole, valid frames; pyrtcm computes the CRC and reads each
frame's message type and reference station id.
"""

from __future__ import annotations

from dataclasses import dataclass

from pyrtcm import RTCMReader
from pyrtcm.exceptions import RTCMMessageError, RTCMParseError, RTCMTypeError
from pyrtcm.rtcmhelpers import calc_crc24q

PREAMBLE = 0xD3
MAX_PAYLOAD = 1023
STATION_MSGS = (1005, 1006, 1007, 1008, 1033)


@dataclass(frozen=True)
class Frame:
    raw: bytes
    msg_type: int
    station_id: int | None


def frame_info(raw: bytes) -> tuple[int, int | None]:
    """(message type, reference station id) of a whole valid frame."""
    msg_type = ((raw[3] << 4) | (raw[4] >> 4)) if len(raw) >= 5 else 0
    station = None
    if len(raw) >= 6:
        station = ((raw[4] & 0x0F) << 8) | raw[5]  # DF003 follows DF002 in every message that has one
    try:
        msg = RTCMReader.parse(raw)
        station = getattr(msg, "DF003", station)
    except (RTCMParseError, RTCMMessageError, RTCMTypeError):
        pass  # a type pyrtcm cannot decode still passes on: the receiver may know it
    return msg_type, station


class RtcmFramer:
    """Incremental framer.  ``feed(chunk)`` -> the whole valid frames completed by it."""

    def __init__(self):
        self.buf = bytearray()
        self.frames_ok = 0
        self.frames_bad = 0     # a frame whose CRC did not match (dropped)
        self.bytes_skipped = 0  # bytes between frames that were not RTCM 3
        self._resyncing = False  # after a bad frame: one count per broken frame, not per stray 0xD3 in it

    def feed(self, chunk: bytes) -> list[Frame]:
        self.buf += chunk
        out: list[Frame] = []
        while True:
            start = self.buf.find(bytes([PREAMBLE]))
            if start < 0:
                self.bytes_skipped += len(self.buf)
                self.buf.clear()
                return out
            if start:
                self.bytes_skipped += start
                del self.buf[:start]
            if len(self.buf) < 3:
                return out
            if self.buf[1] & 0xFC:  # reserved bits set: not a frame start
                self.bytes_skipped += 1
                del self.buf[:1]
                continue
            n = ((self.buf[1] & 0x03) << 8) | self.buf[2]
            total = 3 + n + 3
            if len(self.buf) < total:
                return out
            raw = bytes(self.buf[:total])
            if n == 0 or calc_crc24q(raw[:-3]) != int.from_bytes(raw[-3:], "big"):
                # not a frame (a stray 0xD3) or a broken one: drop one byte and resynchronise
                if n and not self._resyncing:
                    self.frames_bad += 1
                self._resyncing = True
                self.bytes_skipped += 1
                del self.buf[:1]
                continue
            del self.buf[:total]
            self._resyncing = False
            self.frames_ok += 1
            msg_type, station = frame_info(raw)
            out.append(Frame(raw, msg_type, station))
