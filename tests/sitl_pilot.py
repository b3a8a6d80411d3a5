"""The pilots' side of real ArduCopter SITL instances once the GCS is gone: ground truth and a
mode switch.

Each SITL instance sends its telemetry (``--serial0 udpclient``) to the GCS's UDP port.  When the
GCS process dies, that port is free: :class:`SitlPilot` binds every one of them, as a pilot's
controller would listen, and asks each instance for SIM_STATE (MAV_CMD_SET_MESSAGE_INTERVAL): the
simulator's own true position (``lat_int``/``lon_int`` in 1e-7 degrees, ``alt`` metres AMSL), not
the EKF's.  Modes come from the HEARTBEAT (pymavlink's ArduCopter mode table).  It sends from
system id 250, never a heartbeat, so the vehicles' GCS failsafe (SYSID_MYGCS's heartbeats only)
stays on; a mode switch is what a pilot's controller does (MAV_CMD_DO_SET_MODE).

Truth rows: t (epoch s), mission ENU (m, up above the ENU origin's altitude: the homes' ground),
mode name, armed.  127.0.0.1 only.
"""

from __future__ import annotations

import select
import socket
import threading
import time

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

PILOT_SYSID = 250
SIM_STATE_INTERVAL_US = 100_000  # 10 Hz


class SitlPilot:
    """``ports``: vehicle system id -> the dead GCS's UDP port for it; ``frame``: the mission's
    :class:`planning.frames.LocalFrame`."""

    def __init__(self, ports: dict[int, int], frame):
        self.frame = frame
        self.socks: dict[int, socket.socket] = {}
        self.addr: dict[int, tuple[str, int]] = {}
        self.mav: dict[int, M.MAVLink] = {}
        self.rows: dict[int, list[tuple]] = {s: [] for s in ports}
        self.mode: dict[int, str] = {}
        self.armed: dict[int, bool] = {}
        self.acks: list[tuple[int, int, int]] = []  # (sysid, command, result)
        self.modes_seen: dict[int, list[tuple[float, str]]] = {s: [] for s in ports}  # (epoch s, mode) at each change
        for sysid, port in ports.items():
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", port))
            s.setblocking(False)
            self.socks[sysid] = s
            self.mav[sysid] = M.MAVLink(None, srcSystem=PILOT_SYSID, srcComponent=mavutil.mavlink.MAV_COMP_ID_MISSIONPLANNER)
            self.mav[sysid].robust_parsing = True
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, name="sitl-pilot", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        by_fd = {s.fileno(): sysid for sysid, s in self.socks.items()}
        while not self._stop.is_set():
            ready, _, _ = select.select(list(self.socks.values()), [], [], 0.2)
            for s in ready:
                sysid = by_fd[s.fileno()]
                try:
                    data, addr = s.recvfrom(65535)
                except BlockingIOError:
                    continue
                self.addr[sysid] = addr
                for msg in self.mav[sysid].parse_buffer(data) or []:
                    self._take(sysid, msg)

    def _take(self, sysid: int, msg) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            mode = mavutil.mode_mapping_acm.get(msg.custom_mode, str(msg.custom_mode))
            if self.mode.get(sysid) != mode:
                self.modes_seen[sysid].append((time.time(), mode))
            self.mode[sysid] = mode
            self.armed[sysid] = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "SIM_STATE" and sysid in self.mode:
            lat = msg.lat_int * 1e-7 if msg.lat_int else msg.lat
            lon = msg.lon_int * 1e-7 if msg.lon_int else msg.lon
            e, n, _ = self.frame.to_enu(lat, lon, self.frame.alt0)
            with self._lock:
                self.rows[sysid].append((time.time(), float(e), float(n), float(msg.alt) - self.frame.alt0,
                                         self.mode[sysid], self.armed.get(sysid, False)))
        elif kind == "COMMAND_ACK":
            self.acks.append((sysid, msg.command, msg.result))

    def first(self, sysid: int, mode: str) -> float | None:
        """Epoch s of the first heartbeat in ``mode`` heard from the vehicle (None: never)."""
        return next((t for t, m in self.modes_seen[sysid] if m == mode), None)

    def _send(self, sysid: int, msg) -> bool:
        addr = self.addr.get(sysid)
        if addr is None:
            return False
        self.socks[sysid].sendto(msg.pack(self.mav[sysid]), addr)
        return True

    def wait_heard(self, timeout: float = 10.0) -> bool:
        """True once every vehicle has been heard from (its address known)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(s in self.addr and s in self.mode for s in self.socks):
                return True
            time.sleep(0.05)
        return False

    def request_truth(self) -> None:
        """Ask every vehicle for SIM_STATE at 10 Hz."""
        for sysid in self.socks:
            self._send(sysid, M.MAVLink_command_long_message(
                sysid, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                M.MAVLINK_MSG_ID_SIM_STATE, SIM_STATE_INTERVAL_US, 0, 0, 0, 0, 0))

    def set_mode(self, sysid: int, mode: str) -> bool:
        """The pilot switches the vehicle to ``mode`` (an ArduCopter mode name)."""
        number = {v: k for k, v in mavutil.mode_mapping_acm.items()}[mode]
        return self._send(sysid, M.MAVLink_command_long_message(
            sysid, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
            mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number, 0, 0, 0, 0, 0))

    def set_param(self, sysid: int, name: str, value: float) -> bool:
        return self._send(sysid, M.MAVLink_param_set_message(
            sysid, 1, name.encode(), float(value), mavutil.mavlink.MAV_PARAM_TYPE_REAL32))

    def truths(self) -> list[dict]:
        """Every vehicle's truth so far, by system id, as :func:`tests.truth.load_truth` gives it
        (``landed``: disarmed within 0.3 m of the ground)."""
        out = []
        with self._lock:
            rows = {s: list(r) for s, r in self.rows.items()}
        for sysid in sorted(rows):
            r = rows[sysid] or [(time.time(), np.nan, np.nan, np.nan, "", False)]
            enu = np.array([x[1:4] for x in r], dtype=float)
            armed = np.array([float(x[5]) for x in r])
            out.append({"t": np.array([x[0] for x in r]), "enu": enu, "mode": np.array([x[4] for x in r]),
                        "armed": armed, "landed": ((armed == 0) & (enu[:, 2] < 0.3)).astype(float)})
        return out

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for s in self.socks.values():
            s.close()
