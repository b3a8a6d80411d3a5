"""RTCM 3 frames built from pyrtcm's own message tables, the inverse of its parser.

pyrtcm (1.x) parses frames but does not build them.  :func:`encode` walks the same payload
definition pyrtcm decodes with (``RTCM_PAYLOADS_GET`` / ``_MSM``: field names, repeating groups,
MSM satellite/signal/cell masks) and packs the values at the widths and resolutions of
``RTCM_DATA_FIELDS``; pyrtcm's :class:`RTCMMessage` then frames it (preamble, length, CRC-24Q).
So every frame the simulated base sends is one pyrtcm reads back field for field (the tests
check the round trip).  Values are given in the field's physical unit (the resolution is applied
here); fields not given are zero.
"""

from __future__ import annotations

from pyrtcm import RTCMMessage
from pyrtcm.rtcmtypes_core import RTCM_DATA_FIELDS
from pyrtcm.rtcmtypes_get import RTCM_PAYLOADS_GET
from pyrtcm.rtcmtypes_get_msm import RTCM_PAYLOADS_GET_MSM


def _definition(msgtype: int) -> dict:
    key = str(msgtype)
    pdict = RTCM_PAYLOADS_GET_MSM.get(key) or RTCM_PAYLOADS_GET.get(key)
    if not pdict:
        raise ValueError(f"RTCM message type {msgtype} is not in pyrtcm's tables")
    return pdict


class _Bits:
    def __init__(self):
        self.value, self.n = 0, 0

    def put(self, v: int, width: int) -> None:
        self.value = (self.value << width) | (v & ((1 << width) - 1))
        self.n += width

    def payload(self) -> bytes:
        pad = (-self.n) % 8
        return (self.value << pad).to_bytes((self.n + pad) // 8, "big")


def encode(msgtype: int, values: dict) -> bytes:
    """One whole RTCM 3 frame of ``msgtype`` (1005, 1006, 1074, 1084, 1094, ...).

    ``values`` maps pyrtcm's attribute names to physical values, group members with pyrtcm's
    ``_NN`` index suffix (``DF397_03``: the third satellite's rough range).  For MSM messages
    give DF394 (satellite mask), DF395 (signal mask) and DF396 (cell mask, NSat x NSig bits)."""
    bits = _Bits()
    counts: dict[str, int] = {}

    def single(name: str, index: list[int]) -> None:
        atyp, size, res, _ = RTCM_DATA_FIELDS[name]
        if atyp in ("PRN", "CPR", "CSG"):
            return  # derived from the masks; no bits of their own
        if name == "DF396":
            size = counts["NSat"] * counts["NSig"]
        key = name + "".join(f"_{i:02d}" for i in index if i > 0)
        v = msgtype if name == "DF002" else values.get(key, 0)
        v = int(round(v / res)) if res not in (0, 1) else int(round(v))
        if atyp == "INTS" and v < 0:  # sign-magnitude
            v = (1 << (size - 1)) | (-v)
        bits.put(v, size)
        if name in ("DF394", "DF395", "DF396"):
            n = bin(v).count("1")
            counts[{"DF394": "NSat", "DF395": "NSig", "DF396": "NCell"}[name]] = n

    def walk(pdict: dict, index: list[int]) -> None:
        for name, adef in pdict.items():
            if name.endswith("_grp"):
                count_name, gdict = adef
                if isinstance(count_name, int):
                    n = count_name
                else:
                    base = count_name.split("+")[0]
                    n = counts.get(base, values.get(base, 0))
                    counts.setdefault(base, n)
                for i in range(n):
                    walk(gdict, index + [i + 1])
            elif name.endswith("_alt"):
                raise ValueError(f"RTCM {msgtype}: optional groups are not supported by this encoder")
            else:
                single(name, index)

    walk(_definition(msgtype), [])
    return RTCMMessage(payload=bits.payload()).serialize()
