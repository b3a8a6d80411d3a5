"""The simulated vehicle's on-board log: ArduPilot's DataFlash binary format (what pymavlink's
``DFReader_binary``, MAVExplorer and UAV Log Viewer read), one file a boot, kept in a folder as
the autopilot's SD card keeps them (``1.BIN``, ``2.BIN`` …), and served over MAVLink's log
protocol (LOG_REQUEST_LIST / LOG_ENTRY, LOG_REQUEST_DATA / LOG_DATA in 90-byte pieces).

It records what an autopilot can honestly know: its parameters at boot, mode changes, its
messages, what its GNSS receiver reported, its estimated position (the receiver's error
included), its battery.  Record layout: 0xA3 0x95, a type byte, the packed fields; FMT
(type 128) records describe every other type before it is used.
"""

from __future__ import annotations

import struct
from pathlib import Path

HEAD = b"\xa3\x95"
FMT_TYPE = 128
# name: (type id, DataFlash format string, columns); struct codes follow DFReader's table
FORMATS = {
    "PARM": (129, "QNf", "TimeUS,Name,Value"),
    "MODE": (130, "QMBB", "TimeUS,Mode,ModeNum,Rsn"),
    "MSG": (131, "QZ", "TimeUS,Message"),
    "GPS": (132, "QBIHBLLff", "TimeUS,Status,GMS,GWk,NSats,Lat,Lng,Alt,HAcc"),
    "POS": (133, "QLLff", "TimeUS,Lat,Lng,Alt,RelHomeAlt"),
    "BAT": (134, "QffB", "TimeUS,Volt,Curr,RemPct"),
    "ARM": (135, "QBB", "TimeUS,ArmState,Forced"),
}
_STRUCT = {"Q": "Q", "N": "16s", "f": "f", "M": "B", "B": "B", "Z": "64s", "L": "i", "b": "b", "h": "h", "H": "H",
           "i": "i", "I": "I", "n": "4s"}
LOG_DATA_LEN = 90


GPS_EPOCH_UNIX = 315964800  # 1980-01-06T00:00:00Z
GPS_LEAP_S = 18


def gps_week_ms(unix_s: float) -> tuple[int, int]:
    """(GPS week, milliseconds of the week) of a Unix time: what the receiver's clock says."""
    t = unix_s - GPS_EPOCH_UNIX + GPS_LEAP_S
    week = int(t // 604800)
    return week, int(round((t - week * 604800) * 1000))


def _pack(fmt: str) -> struct.Struct:
    return struct.Struct("<" + "".join(_STRUCT[c] for c in fmt))


def _text(s: str, n: int) -> bytes:
    return s.encode("ascii", "replace")[:n].ljust(n, b"\x00")


class DataFlashLog:
    """Writes one .BIN file; ``write(name, *values)`` with TimeUS first (microseconds since boot)."""

    def __init__(self, path: Path):
        self.path = path
        # unbuffered: every record reaches the file whole, so a log listed (and downloaded) while
        # it is being written ends on a record boundary
        self.f = open(path, "wb", buffering=0)
        self._structs = {}
        fmt_struct = struct.Struct("<BB4s16s64s")
        head = [HEAD + bytes([FMT_TYPE]) + fmt_struct.pack(FMT_TYPE, 3 + fmt_struct.size, b"FMT", b"BBnNZ",
                                                           b"Type,Length,Name,Format,Columns")]
        for name, (tid, fmt, cols) in FORMATS.items():
            st = _pack(fmt)
            self._structs[name] = (tid, fmt, st)
            head.append(HEAD + bytes([FMT_TYPE]) + fmt_struct.pack(tid, 3 + st.size, _text(name, 4), _text(fmt, 16),
                                                                   _text(cols, 64)))
        self.f.write(b"".join(head))

    def write(self, name: str, *values) -> None:
        tid, fmt, st = self._structs[name]
        vals = [(_text(v, 64 if c == "Z" else 16 if c == "N" else 4) if isinstance(v, str) else v)
                for c, v in zip(fmt, values)]
        self.f.write(HEAD + bytes([tid]) + st.pack(*vals))

    def close(self) -> None:
        self.f.close()


class LogStore:
    """The vehicle's log folder: ``N.BIN`` files, N from 1; the newest is the one being written."""

    def __init__(self, folder: Path):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)

    def logs(self) -> list[Path]:
        return sorted(self.folder.glob("*.BIN"), key=lambda p: int(p.stem))

    def new_log(self) -> DataFlashLog:
        n = max((int(p.stem) for p in self.logs()), default=0) + 1
        return DataFlashLog(self.folder / f"{n}.BIN")

    def entry(self, log_id: int) -> Path | None:
        p = self.folder / f"{log_id}.BIN"
        return p if p.is_file() else None
