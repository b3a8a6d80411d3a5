"""The simulated vehicle's ground truth, 10 Hz CSV: wall time (s since epoch), true NED
position (m about home) and velocity (m/s), true lat/lon/alt, mode, armed, landed; the
position error of its GNSS receiver and what it reported (fix type, h_acc m); the wind it flew in
(north, east m/s), its battery (percent) and its true heading (``yaw_deg``, compass degrees), so
a flight is judged on what really happened, in what air, and what the vehicle believed; and
``stalled_s``, the wall seconds its physics loop has lost so far to a starved process (a loaded
machine, not the vehicle: it flew that much less); ``images``, the pictures its camera has taken
(a row is written at each, :mod:`sitl.camera`), and its gimbal's true pitch (deg)."""

from __future__ import annotations

import time

HEADER = ("t,north,east,down,vn,ve,vd,lat,lon,alt,mode,armed,landed,"
          "gps_err_n,gps_err_e,gps_err_d,fix_type,h_acc,wind_n,wind_e,battery_pct,yaw_deg,stalled_s,images,gimbal_pitch_deg\n")
PERIOD_S = 0.1


class TruthLog:
    def __init__(self, path: str):
        self.f = open(path, "w", buffering=1)
        self.f.write(HEADER)
        self.last = -1.0

    def due(self, now: float) -> bool:
        return now - self.last >= PERIOD_S

    def write(self, now: float, pos, vel, lat: float, lon: float, alt: float, mode: str, armed: bool,
              landed: bool, err, fix_type: int, h_acc: float, wind=(0.0, 0.0), battery_pct: float = 100.0,
              yaw_deg: float = 0.0, stalled_s: float = 0.0, images: int = 0, gimbal_pitch_deg: float = 0.0,
              epoch: float | None = None) -> None:
        """One row at vehicle time ``now`` (s since boot); ``epoch``: its Unix time (s; the machine's if None)."""
        self.last = now
        p, v = pos, vel
        self.f.write(f"{time.time() if epoch is None else epoch:.3f},{p[0]:.3f},{p[1]:.3f},{p[2]:.3f},{v[0]:.3f},{v[1]:.3f},{v[2]:.3f},"
                     f"{lat:.8f},{lon:.8f},{alt:.3f},{mode},{int(armed)},{int(landed)},"
                     f"{err[0]:.3f},{err[1]:.3f},{err[2]:.3f},{fix_type},{h_acc:.3f},"
                     f"{wind[0]:.3f},{wind[1]:.3f},{battery_pct:.2f},{yaw_deg % 360.0:.2f},{stalled_s:.3f},{images},{gimbal_pitch_deg:.2f}\n")

    def close(self) -> None:
        self.f.close()
