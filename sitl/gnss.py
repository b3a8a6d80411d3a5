"""The simulated vehicle's GNSS receiver: how wrong its position is, and what it says about it.

A receiver has a class chosen at launch (``--gnss``):

==============  ===========================================  ========  =============
class           what it is                                   fix type  1 sigma horiz.
==============  ===========================================  ========  =============
``ideal``       what ArduPilot SITL's simulated GPS reports   6         0.03 m
                by default (RTK fixed, no base needed); not
                a real receiver: the default, so the shipped
                missions fly as they always have
``standalone``  a 3DR Solo's u-blox, no corrections           3         1.2 m
``dgps``        SBAS/DGPS corrections                         4         0.7 m
``rtk``         an RTK-capable receiver (u-blox F9P): 3-D     3/5/6     1.2 / 0.35 /
                without corrections, RTK float, then RTK                0.025 m
                fixed while RTCM 3 keeps arriving
==============  ===========================================  ========  =============

The error is a sum of two parts, each a unit-variance random process scaled by the current
accuracy: a part shared by every receiver of the fleet (same sky: orbit, clock and atmosphere
errors), a deterministic function of wall time and the fleet's ``sky_seed`` so that separate
vehicle processes agree on it; and a part of the receiver's own (multipath, noise), a first-order
Gauss-Markov process.  The split makes two standalone receivers differ by about 1.3 m (1 sigma)
relative to each other while each wanders 1.2 m, as the field sees.  When the accuracy changes
(a fix gained or lost) the error's scale follows with the EKF's time constant, so the position
converges or drifts rather than jumping.

RTK states (``rtk`` class): corrections count when a whole, CRC-valid RTCM 3 frame arrives
(reassembled from GPS_RTCM_DATA fragments); the receiver needs a station position (1005/1006) and
observations (MSM, 1071-1127) that keep coming.  3-D -> RTK float after ``FLOAT_AFTER_S`` of
corrections, float -> fixed after ``FIX_AFTER_S`` more; with corrections older than
``FIXED_HOLD_S`` it falls back to float, older than ``FLOAT_HOLD_S`` to 3-D.

Units: metres, seconds; errors NED.  Reported accuracy (GPS_RAW_INT h_acc/v_acc) is the
receiver's 1-sigma estimate, as a u-blox reports it.
"""

from __future__ import annotations

import io
import math
import random
import time
from dataclasses import dataclass

from pyrtcm import RTCMReader
from pyrtcm.rtcmtypes_core import ERR_LOG

# fix types as GPS_RAW_INT carries them
NO_FIX, FIX_3D, FIX_DGPS, RTK_FLOAT, RTK_FIXED = 1, 3, 4, 5, 6


@dataclass(frozen=True)
class Accuracy:
    """One fix level: GPS_RAW_INT fix type, 1-sigma horizontal and vertical error (m), satellites."""

    fix_type: int
    sigma_h: float
    sigma_v: float
    sats: int


STANDALONE = Accuracy(FIX_3D, 1.2, 2.0, 12)
DGPS = Accuracy(FIX_DGPS, 0.7, 1.2, 14)
FLOAT = Accuracy(RTK_FLOAT, 0.35, 0.6, 18)
FIXED = Accuracy(RTK_FIXED, 0.025, 0.04, 18)
IDEAL = Accuracy(RTK_FIXED, 0.03, 0.05, 16)
GNSS_CLASSES = ("ideal", "standalone", "dgps", "rtk")

SHARED_FRACTION = 0.55   # share of the error variance common to the fleet (same sky)
OWN_TAU_S = 30.0         # s: correlation time of a receiver's own error
SKY_PERIODS_S = (60.0, 400.0)  # s: range of the shared error's wander
EKF_TAU_S = 2.0          # s: how fast the error's scale follows a change of accuracy
FLOAT_AFTER_S = 1.0      # s of corrections before RTK float
FIX_AFTER_S = 6.0        # s in float (corrections flowing) before RTK fixed
FIXED_HOLD_S = 5.0       # corrections older than this: fixed falls back to float
FLOAT_HOLD_S = 20.0      # older than this: float falls back to 3-D
STATION_HOLD_S = 60.0    # a station position (1005/1006) older than this no longer counts
STATION_MSGS = {1005, 1006}
MSM_MSGS = set(range(1071, 1128))


class SkyError:
    """The fleet's shared error: per axis a sum of sinusoids of seeded periods and phases with unit
    variance, evaluated at wall time, so every vehicle process computes the same value."""

    N = 4

    def __init__(self, sky_seed: int):
        r = random.Random(f"sky-{sky_seed}")
        lo, hi = SKY_PERIODS_S
        self.terms = [[(2 * math.pi / r.uniform(lo, hi), r.uniform(0, 2 * math.pi)) for _ in range(self.N)]
                      for _axis in range(3)]
        self.amp = math.sqrt(2.0 / self.N)
        self._last: tuple[float, list[float]] | None = None  # (t, error): read several times a step

    def at(self, t: float) -> list[float]:
        if self._last is not None and self._last[0] == t:
            return list(self._last[1])
        value = [self.amp * sum(math.sin(w * t + ph) for w, ph in axis) for axis in self.terms]
        self._last = (t, value)
        return list(value)


class GnssReceiver:
    """One receiver.  Call :meth:`step` each physics tick, :meth:`feed_rtcm` with every
    reassembled GPS_RTCM_DATA buffer; read :attr:`accuracy`, :meth:`error`, :attr:`h_acc`."""

    def __init__(self, kind: str, rng: random.Random, sky_seed: int = 0, wall=time.time):
        if kind not in GNSS_CLASSES:
            raise ValueError(f"GNSS class must be one of {', '.join(GNSS_CLASSES)}, got {kind!r}")
        self.kind, self.rng, self.wall = kind, rng, wall
        self.sky = SkyError(sky_seed)
        self.own = [rng.gauss(0, 1) for _ in range(3)]  # stationary from boot: the offset is there already
        self.state = {"ideal": IDEAL, "standalone": STANDALONE, "dgps": DGPS, "rtk": STANDALONE}[kind]
        self.scale_h, self.scale_v = self.state.sigma_h, self.state.sigma_v
        self.last_obs: float | None = None      # s (receiver clock) of the last MSM observation frame
        self.last_station: float | None = None  # s of the last 1005/1006
        self.station_id: int | None = None
        self.corrections_since: float | None = None  # s when corrections started flowing
        self.float_since: float | None = None
        self.frames_ok = 0
        self.frames_bad = 0
        self.bytes_in = 0
        self.now = 0.0
        self.arrivals = None  # file: one "CRC,monotonic s" line per valid frame (latency benchmark)

    def restart_own_error(self, rng: random.Random) -> None:
        """The receiver's own error (multipath, noise) drawn afresh from ``rng``, which it then
        steps on (the vehicle's first arming: :meth:`sitl.vehicle.SimVehicle.start_air`)."""
        self.rng = rng
        self.own = [rng.gauss(0, 1) for _ in range(3)]

    # ------------------------------------------------------------------ corrections
    def feed_rtcm(self, buf: bytes) -> None:
        """One reassembled GPS_RTCM_DATA buffer: whole RTCM 3 frames, CRC-checked (pyrtcm)."""
        self.bytes_in += len(buf)
        errors = []
        reader = RTCMReader(io.BytesIO(buf), quitonerror=ERR_LOG, errorhandler=errors.append)
        for raw, msg in reader:
            if raw is None or msg is None:
                continue
            ident = int(msg.identity) if str(msg.identity).isdigit() else 0
            self.frames_ok += 1
            if self.arrivals is not None:
                self.arrivals.write(f"{raw[-3:].hex()},{time.monotonic():.6f}\n")
            if ident in STATION_MSGS:
                self.last_station = self.now
                self.station_id = getattr(msg, "DF003", None)
            elif ident in MSM_MSGS:
                self.last_obs = self.now
        self.frames_bad += len(errors)

    def corrections_age(self) -> float | None:
        """Seconds since usable corrections (station known, observations) last arrived."""
        if self.last_obs is None or self.last_station is None or self.now - self.last_station > STATION_HOLD_S:
            return None
        return self.now - self.last_obs

    # ------------------------------------------------------------------ time step
    def step(self, now: float, dt: float) -> None:
        self.now = now
        if self.kind == "rtk":
            self._rtk_state(now)
        a = math.exp(-dt / OWN_TAU_S)
        for i in range(3):
            self.own[i] = a * self.own[i] + math.sqrt(1 - a * a) * self.rng.gauss(0, 1)
        k = min(1.0, dt / EKF_TAU_S)
        self.scale_h += (self.state.sigma_h - self.scale_h) * k
        self.scale_v += (self.state.sigma_v - self.scale_v) * k

    def _rtk_state(self, now: float) -> None:
        age = self.corrections_age()
        fix = self.state.fix_type
        if age is not None and age <= FIXED_HOLD_S:
            if self.corrections_since is None:
                self.corrections_since = now
            if fix == FIX_3D and now - self.corrections_since >= FLOAT_AFTER_S:
                self.state, self.float_since = FLOAT, now
            elif fix == RTK_FLOAT and now - (self.float_since or now) >= FIX_AFTER_S:
                self.state = FIXED
            return
        self.corrections_since = None
        if fix == RTK_FIXED:
            self.state, self.float_since = FLOAT, now  # stale corrections: the ambiguities are lost
        elif fix == RTK_FLOAT and (age is None or age > FLOAT_HOLD_S):
            self.state = STANDALONE

    # ------------------------------------------------------------------ what it reports
    @property
    def accuracy(self) -> Accuracy:
        return self.state

    @property
    def fix_type(self) -> int:
        return self.state.fix_type

    @property
    def h_acc(self) -> float:
        """Reported 1-sigma horizontal accuracy, m (follows the error's scale)."""
        return max(self.scale_h, self.state.sigma_h)

    @property
    def v_acc(self) -> float:
        return max(self.scale_v, self.state.sigma_v)

    def error(self) -> list[float]:
        """Present position error (m, NED): what the receiver reports minus the truth."""
        sky = self.sky.at(self.wall())
        fs, fo = math.sqrt(SHARED_FRACTION), math.sqrt(1 - SHARED_FRACTION)
        # horizontal 1-sigma per axis is sigma_h / sqrt(2) so that the radial 1-sigma is sigma_h
        sh = self.scale_h / math.sqrt(2)
        return [sh * (fs * sky[0] + fo * self.own[0]), sh * (fs * sky[1] + fo * self.own[1]),
                self.scale_v * (fs * sky[2] + fo * self.own[2])]


class RtcmReassembly:
    """GPS_RTCM_DATA fragments -> whole buffers, as ArduPilot's AP_GPS::handle_gps_rtcm_fragment:
    flags bit 0 = fragmented, bits 1-2 the fragment id, bits 3-7 the sequence id; a buffer is whole
    when all four fragments are in, or every fragment before the first short one."""

    FRAG_LEN = 180

    def __init__(self):
        self.seq: int | None = None
        self.frags: dict[int, bytes] = {}

    def add(self, flags: int, data: bytes) -> bytes | None:
        if not flags & 1:
            return data
        frag, seq = (flags >> 1) & 0x3, (flags >> 3) & 0x1F
        if seq != self.seq:
            self.seq, self.frags = seq, {}
        self.frags[frag] = data
        short = [i for i, d in self.frags.items() if len(d) < self.FRAG_LEN]
        last = min(short) if short else (3 if len(self.frags) == 4 else None)
        if last is None or any(i not in self.frags for i in range(last + 1)):
            return None
        buf = b"".join(self.frags[i] for i in range(last + 1))
        self.seq, self.frags = None, {}
        return buf
