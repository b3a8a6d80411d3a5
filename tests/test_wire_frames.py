"""The adapter's byte-level frames (wire.frames) against pymavlink: the same frames found in a
datagram, the same header fields, and re-framed byte for byte as pymavlink packs them
(wire.reframe.Framer), over every message of the ArduPilot dialect (issue 25: the link
adapter's CPU)."""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v10 import ardupilotmega as m1
from pymavlink.dialects.v20 import ardupilotmega as m2

from wire.frames import split, to_v1, to_v2
from wire.reframe import Framer, new_parser
from wire.signing import accepts

INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
              "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
              "uint64_t": (0, 2**64 - 1), "uint8_t_mavlink_version": (0, 255)}


def _value(rng: random.Random, ftype: str, length: int, zero: bool):
    """A random field value (``zero``: the zero a MAVLink 1 sender implies, and often small ones:
    trailing zeros are what MAVLink 2 truncates)."""
    if ftype == "char":
        return b"" if zero else bytes(rng.choice(b"ABCxyz019") for _ in range(rng.randint(0, length)))

    def one():
        if zero or rng.random() < 0.25:
            return 0
        if ftype in ("float", "double"):
            return rng.choice([rng.uniform(-1e4, 1e4), 1.5, -0.25])
        lo, hi = INT_RANGES[ftype]
        return rng.randint(lo, hi)
    return [one() for _ in range(length)] if length else one()


def _message(rng: random.Random, cls, extensions_zero: bool):
    v1 = m1.mavlink_map.get(cls.id)
    base = set(v1.fieldnames) if v1 is not None else set(cls.fieldnames)
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        args.append(_value(rng, ftype, length, zero=extensions_zero and name not in base))
    if "target_system" in cls.fieldnames and rng.random() < 0.6:
        args[cls.fieldnames.index("target_system")] = 2  # the link id the adapter re-addresses
    return cls(*args)


def _messages(seed: int):
    rng = random.Random(seed)
    for msgid, cls in sorted(m2.mavlink_map.items()):
        for k in range(3):
            yield _message(rng, cls, extensions_zero=k == 0)


def _packed(m, version: int, sysid: int = 1, comp: int = 1, seq: int = 7) -> bytes:
    mav = m2.MAVLink(None, srcSystem=sysid, srcComponent=comp)
    mav.seq = seq
    return m.pack(mav, force_mavlink1=version == 1)


def test_every_message_is_split_and_re_framed_byte_for_byte_as_pymavlink_packs_it():
    framer, parser = Framer(), new_parser()
    checked = {"v2": 0, "v1": 0, "v1 refused": 0}
    for m in _messages(25):
        for version in (1, 2):
            if version == 1 and (m.id > 255 or m.id not in m1.mavlink_map):
                continue
            try:
                buf = _packed(m, version)
            except Exception:  # noqa: BLE001 - pymavlink cannot pack some random values as MAVLink 1
                continue
            parsed = parser.parse_buffer(buf)
            assert parsed and len(parsed) == 1 and parsed[0].get_type() != "BAD_DATA", m.get_type()
            pm = parsed[0]
            frames, bad = split(buf)
            assert bad == 0 and len(frames) == 1, m.get_type()
            f = frames[0]
            assert (f.buf, f.version, f.seq, f.sysid, f.compid, f.msgid) == (
                buf, version, pm.get_seq(), pm.get_srcSystem(), pm.get_srcComponent(), pm.get_msgId())
            target = (2, 1)
            assert to_v2(f, 3, target) == framer.v2(parser.parse_buffer(buf)[0], 3, target), m.get_type()
            checked["v2"] += 1
            want = framer.v1(parser.parse_buffer(buf)[0], 3, target)
            got = to_v1(f, 3, target)
            if isinstance(want, str):
                assert got is None, (m.get_type(), want)
                checked["v1 refused"] += 1
            else:
                assert got == want, m.get_type()
                checked["v1"] += 1
    assert checked["v2"] > 600 and checked["v1"] > 300 and checked["v1 refused"] > 50, checked


def test_a_datagram_of_many_frames_with_damage_splits_as_pymavlink_parses_it():
    rng = random.Random(3)
    msgs = [m for m, _ in zip(_messages(4), range(400))]
    bufs = []
    for m in msgs:
        try:
            bufs.append(_packed(m, rng.choice((1, 2)) if m.id <= 255 and m.id in m1.mavlink_map else 2,
                                sysid=rng.randint(1, 255), seq=rng.randint(0, 255)))
        except Exception:  # noqa: BLE001 - as above
            continue
    damaged = list(bufs)
    for k in range(0, len(damaged), 7):  # a flipped payload byte: a CRC that does not check
        b = bytearray(damaged[k])
        b[len(b) // 2] ^= 0x5A
        damaged[k] = bytes(b)
    for k in range(3, len(damaged), 11):  # junk between frames
        damaged[k] = b"\x00\x11junk" + damaged[k]
    data = b"".join(damaged)
    parser = new_parser()
    want = parser.parse_buffer(data)
    good = [m for m in want if m.get_type() != "BAD_DATA"]
    frames, bad = split(data)
    assert [f.buf for f in frames] == [bytes(m.get_msgbuf()) for m in good]
    assert bad == len(want) - len(good) > 0
    # a frame cut short at the end of a datagram is bad, not kept for the next one (UDP: one
    # datagram, whole frames)
    frames, bad = split(bufs[0] + bufs[1][:-3])
    assert [f.buf for f in frames] == [bufs[0]] and bad == 1


def test_an_extension_in_use_cannot_go_as_mavlink1_and_a_zero_one_can():
    gps = m2.MAVLink_gps_raw_int_message(1, 6, 1, 2, 3, 4, 5, 6, 7, 12, 0, 0, 0, 0, 0, 0)
    f = split(_packed(gps, 2))[0][0]
    assert to_v1(f, 1) is not None and len(to_v1(f, 1)) == 6 + m1.MAVLink_gps_raw_int_message.unpacker.size + 2
    gps.h_acc = 20
    f = split(_packed(gps, 2))[0][0]
    assert to_v1(f, 1) is None
    assert "h_acc" in Framer().v1(new_parser().parse_buffer(_packed(gps, 2))[0], 1)


@pytest.mark.parametrize("version", [1, 2])
def test_only_a_target_system_of_the_link_id_is_re_addressed(version):
    p = new_parser()
    for target, want in ((2, 1), (5, 5), (0, 0)):
        cmd = m2.MAVLink_command_long_message(target, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        f = split(_packed(cmd, version))[0][0]
        out = to_v2(f, 255, (2, 1))
        assert p.parse_buffer(out)[0].target_system == want


def _signing(key: bytes, link_id: int = 3, timestamp: int = 10**12) -> m2.MAVLinkSigning:
    s = m2.MAVLinkSigning()
    s.secret_key, s.sign_outgoing, s.link_id, s.timestamp = key, True, link_id, timestamp
    return s


def test_every_message_is_signed_byte_for_byte_as_pymavlink_signs_it():
    """Signing on the frame's bytes (the adapter's signed link) makes pymavlink's frames: the same
    SIGNED flag, CRC, link id, timestamp and signature, the timestamp advanced alike."""
    framer, parser = Framer(), new_parser()
    ours, theirs = _signing(b"k" * 32), _signing(b"k" * 32)
    n = 0
    for m in _messages(26):
        buf = _packed(m, 2)
        f = split(buf)[0][0]
        target = (2, 1)
        want = framer.v2(parser.parse_buffer(buf)[0], 3, target, signing=theirs)
        assert to_v2(f, 3, target, signing=ours) == want, m.get_type()
        assert split(want)[0][0].signed
        n += 1
    assert n > 600 and ours.timestamp == theirs.timestamp == 10**12 + n


def test_signatures_are_accepted_and_refused_as_pymavlinks_parser_decides():
    """accepts() on split frames against pymavlink's parser on the same bytes: good signatures,
    another key, a replayed (old) timestamp, unsigned frames before and after the callback turns
    strict, and a radio's own message; the same verdicts and the same counts."""
    key = b"s" * 32
    good, other = _signing(key, timestamp=5 * 10**11), _signing(b"x" * 32, timestamp=5 * 10**11)
    framer = Framer()
    stream = []
    for k, m in zip(range(60), _messages(7)):
        buf = _packed(m, 2, seq=k % 256)
        kind = k % 5
        if kind == 0:
            stream.append(buf)  # unsigned
        elif kind == 1:
            stream.append(framer.v2(new_parser().parse_buffer(buf)[0], 1, signing=other))
        else:
            stream.append(framer.v2(new_parser().parse_buffer(buf)[0], 1, signing=good))
        if kind == 2 and k in (12, 42):
            stream.append(stream[-1])  # a replay: its timestamp is not newer
    stream.append(_packed(m2.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7), 2))

    strict = {"on": False}  # unsigned frames pass until the vehicle is seen to sign, as the adapter's callback

    def checker():
        p = new_parser()
        p.signing.secret_key, p.signing.timestamp = key, 5 * 10**11
        p.signing.allow_unsigned_callback = lambda _mav, msg_id: (not strict["on"]
                                                                  or msg_id == m2.MAVLINK_MSG_ID_RADIO_STATUS)
        return p

    ref, ours = checker(), checker()
    verdicts = {"ref": [], "ours": []}
    for i, buf in enumerate(stream):
        strict["on"] = i > len(stream) // 2
        got = ref.parse_buffer(buf) or []
        verdicts["ref"].append(bool(got) and got[0].get_type() != "BAD_DATA")
        verdicts["ours"].append(accepts(ours, split(buf)[0][0]))
    assert verdicts["ours"] == verdicts["ref"]
    assert True in verdicts["ours"] and False in verdicts["ours"]
    for name in ("sig_count", "goodsig_count", "badsig_count", "unsigned_count", "reject_count"):
        assert getattr(ours.signing, name) == getattr(ref.signing, name), name
    assert ours.signing.reject_count > 0 and ours.signing.unsigned_count > 0 and ours.signing.badsig_count > 0
