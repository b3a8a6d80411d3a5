"""MAVLink 2 signing shared by the GCS's link adapter and the simulated vehicle: the timestamp's
epoch and unit, the messages a signed ArduPilot link still takes unsigned, and pymavlink's own
signing applied to frames held as bytes (:mod:`wire.frames`): its ``sign_packet`` makes a
signature, its parser's ``check_signature`` checks one (the key, and the timestamp against the
stream's last, a new stream at most a minute behind), so no frame is decoded to be signed."""

from __future__ import annotations

import time
from types import SimpleNamespace

from pymavlink.dialects.v20 import ardupilotmega as _v2

# GCS_Signing.cpp's accept_list: a radio's own messages, which it cannot sign
ACCEPT_UNSIGNED = frozenset({_v2.MAVLINK_MSG_ID_RADIO_STATUS, _v2.MAVLINK_MSG_ID_RADIO})
EPOCH_2015 = 1420070400  # s: signing timestamps count 10 us units from 2015-01-01 UTC


def signing_timestamp(unix_s: float | None = None) -> int:
    """A MAVLink signing timestamp (10 us units since 2015-01-01 UTC) for a Unix time (now)."""
    t = time.time() if unix_s is None else unix_s
    return int(max(t - EPOCH_2015, 0.0) * 1e5)


class _Signable:
    """What pymavlink's ``MAVLink_message.sign_packet`` reads and extends: the frame's bytes."""

    __slots__ = ("_msgbuf",)

    def __init__(self, buf: bytes) -> None:
        self._msgbuf = bytearray(buf)


def sign(frame: bytes, signing) -> bytes:
    """A MAVLink 2 frame whose header has the SIGNED flag and whose CRC covers it, signed by
    pymavlink's ``sign_packet`` with ``signing`` (a ``MAVLinkSigning``: key, link id, timestamp,
    which it advances): link id, timestamp and signature appended."""
    s = _Signable(frame)
    _v2.MAVLink_message.sign_packet(s, SimpleNamespace(signing=signing))
    return bytes(s._msgbuf)


def accepts(parser, frame) -> bool:
    """Whether ``parser`` (a pymavlink ``MAVLink`` whose ``signing`` has a secret key) takes a
    checked frame (:class:`wire.frames.Frame`: ``buf``, ``signed``, ``sysid``, ``compid``,
    ``msgid``), as its ``decode`` decides and counts it: a signed frame by its
    ``check_signature``; one unsigned or wrongly signed only if its ``allow_unsigned_callback``
    says so."""
    sig = parser.signing
    if frame.signed:
        sig.sig_count += 1
        if parser.check_signature(bytearray(frame.buf), frame.sysid, frame.compid):
            sig.goodsig_count += 1
            return True
        sig.badsig_count += 1
    allow = sig.allow_unsigned_callback
    if allow is None:
        return False
    if allow(parser, frame.msgid):
        sig.unsigned_count += 1
        return True
    sig.reject_count += 1
    return False
