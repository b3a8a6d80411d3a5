"""The air mass the simulated vehicles fly in: a mean wind, Dryden turbulence and discrete gusts,
shared by the whole fleet, plus gusts injected as faults on one vehicle.  Horizontal only, NED,
m/s; directions are compass degrees.

The day's wind is given as pilots say it, ``SPEED[@FROM][,gust=G][,turb=T]`` (:func:`parse_wind`):
the mean speed (m/s), the direction it blows *from* (default 0, north), the peak speed in gusts
(``gust``: "5 gusting 8"), and the turbulence 1 sigma per horizontal axis (``turb``, m/s; default
:data:`DEFAULT_TURB_FRACTION` of the mean speed, ``turb=0`` for none).

Turbulence (stated spectrum): each horizontal axis has the first-order Dryden spectrum
``S(f) = 4 sigma^2 tau / (1 + (2 pi f tau)^2)`` (one-sided, m^2/s^2/Hz), ``tau = L / U`` with the
MIL-F-8785C low-altitude scale length ``L`` for the flight height (:data:`SCALE_LENGTH_M`, about
67 m at 10 m) and ``U`` the mean wind (at least 1 m/s).  It is synthesised as a sum of
:data:`N_TONES` sinusoids at log-spaced frequencies (0.002-2 Hz) whose amplitudes follow that
spectrum, scaled to variance ``sigma^2``, with seeded phases.

Gusts: discrete "1 - cos" gusts (the MIL-F-8785C discrete gust shape) arriving as a Poisson
process (mean interval :data:`GUST_INTERVAL_S`), each lasting 2-6 s, peaking at 50-100 % of
``G - SPEED`` on top of the mean, from the mean wind's direction +/- 15 deg; where two overlap
the stronger one blows, so no gust exceeds ``G`` (turbulence comes on top).

The turbulence and the gusts are functions of the air's time and the *air seed* only, so every
vehicle process of a fleet (same seed) flies in the same air: the fleet's spacing (2-4 m) is far
below the turbulence scale length.  The air's time is the vehicle's
(:meth:`sitl.vehicle.SimVehicle.air_time`): wall time until it first arms, the time since then
after, so a seed's gusts meet every run of it at the same moments of its flight.  A fault gust (:meth:`Wind.add_gust`) is one vehicle's own.
"""

from __future__ import annotations

import math
import random
import re
import time
from dataclasses import dataclass

DEFAULT_TURB_FRACTION = 0.15
SCALE_LENGTH_M = 67.0  # MIL-F-8785C L_u at 10 m (33 ft): h / (0.177 + 0.000823 h)^1.2, h in ft
N_TONES = 40
F_LO_HZ, F_HI_HZ = 0.002, 2.0
GUST_INTERVAL_S = 20.0
GUST_DURATION_S = (2.0, 6.0)
GUST_BUCKET_S = 60.0  # gusts are drawn per minute of wall time, so any process can find them
MAX_WIND_MPS = 25.0   # above this no small multicopter flies; refused as a typo


class WindSpecError(ValueError):
    """A --wind value that cannot be used; the message quotes it and says what is wrong."""


@dataclass(frozen=True)
class WindSpec:
    speed: float                # mean wind, m/s
    from_deg: float = 0.0       # compass direction it blows from, deg
    gust: float | None = None   # peak speed in gusts, m/s (>= speed), None: no gusts
    turb: float | None = None   # turbulence 1 sigma per horizontal axis, m/s; None: the default share

    @property
    def toward_deg(self) -> float:
        return (self.from_deg + 180.0) % 360.0

    @property
    def turb_sigma(self) -> float:
        return self.turb if self.turb is not None else DEFAULT_TURB_FRACTION * self.speed

    def to_spec(self) -> str:
        s = f"{self.speed:g}@{self.from_deg:g}"
        if self.gust is not None:
            s += f",gust={self.gust:g}"
        if self.turb is not None:
            s += f",turb={self.turb:g}"
        return s

    def to_dict(self) -> dict:
        return {"speed_mps": self.speed, "from_deg": self.from_deg, "gust_mps": self.gust,
                "turb_sigma_mps": self.turb_sigma}


CALM = WindSpec(0.0)
_WIND = re.compile(r"^(?P<speed>\d+(\.\d*)?)(@(?P<dir>\d+(\.\d*)?))?(?P<rest>(,[a-z]+=[^,]+)*)$")


def parse_wind(spec: str) -> WindSpec:
    """``SPEED[@FROM][,gust=G][,turb=T]`` (m/s, compass deg the wind blows from)."""
    example = "e.g. 5@270,gust=8 (5 m/s from the west, gusting 8)"
    m = _WIND.match(str(spec).strip())
    if not m:
        raise WindSpecError(f"--wind {spec!r}: expected SPEED[@FROM_DEG][,gust=G][,turb=T] in m/s and compass "
                            f"degrees, {example}")
    speed = float(m["speed"])
    from_deg = float(m["dir"]) if m["dir"] is not None else 0.0
    if speed > MAX_WIND_MPS:
        raise WindSpecError(f"--wind {spec!r}: {speed:g} m/s is above {MAX_WIND_MPS:g} m/s, beyond any flight")
    if from_deg >= 360.0:
        raise WindSpecError(f"--wind {spec!r}: direction {from_deg:g} deg must be 0 to 359 (compass, from)")
    keys: dict[str, float] = {}
    for item in filter(None, m["rest"].split(",")):
        k, v = item.split("=", 1)
        if k not in ("gust", "turb"):
            raise WindSpecError(f"--wind {spec!r}: unknown key {k!r} (known: gust, turb), {example}")
        try:
            keys[k] = float(v)
        except ValueError:
            raise WindSpecError(f"--wind {spec!r}: {k}={v!r} is not a number (m/s)") from None
        if not math.isfinite(keys[k]) or keys[k] < 0:
            raise WindSpecError(f"--wind {spec!r}: {k}={v} must be a speed of 0 or more (m/s)")
    gust = keys.get("gust")
    if gust is not None and gust < speed:
        raise WindSpecError(f"--wind {spec!r}: gust={gust:g} is the peak speed in gusts, so it is at least the "
                            f"mean {speed:g} m/s")
    if gust is not None and gust > MAX_WIND_MPS:
        raise WindSpecError(f"--wind {spec!r}: gust={gust:g} m/s is above {MAX_WIND_MPS:g} m/s, beyond any flight")
    return WindSpec(speed, from_deg, gust, keys.get("turb"))


def dryden_psd(f_hz, sigma: float, tau_s: float):
    """One-sided first-order Dryden spectrum (m^2/s^2/Hz) with variance ``sigma^2``."""
    return 4.0 * sigma ** 2 * tau_s / (1.0 + (2.0 * math.pi * f_hz * tau_s) ** 2)


class Air:
    """The fleet's shared air: turbulence and gusts as functions of wall time and the air seed."""

    def __init__(self, spec: WindSpec, air_seed: int):
        self.spec, self.seed = spec, air_seed
        self.tau = SCALE_LENGTH_M / max(spec.speed, 1.0)
        r = random.Random(f"air-{air_seed}")
        sigma = spec.turb_sigma
        ratio = (F_HI_HZ / F_LO_HZ) ** (1.0 / (N_TONES - 1))
        freqs = [F_LO_HZ * ratio ** i for i in range(N_TONES)]
        self.tones: list[list[tuple[float, float, float]]] = []
        for _axis in range(2 if sigma > 0 else 0):
            amps = [math.sqrt(2.0 * dryden_psd(f, 1.0, self.tau) * f * math.log(ratio)) for f in freqs]
            norm = sigma / math.sqrt(sum(a * a for a in amps) / 2.0) if sigma > 0 else 0.0
            self.tones.append([(2 * math.pi * f * r.uniform(0.97, 1.03), a * norm, r.uniform(0, 2 * math.pi))
                               for f, a in zip(freqs, amps)])
        self._gusts: dict[int, list[tuple[float, float, float, float]]] = {}
        self._last: tuple[float, tuple[float, float]] | None = None  # (t, turbulence): vehicles in one process share it

    @classmethod
    def shared(cls, spec: WindSpec, air_seed: int) -> "Air":
        """The one :class:`Air` of this spec and seed in the process: vehicles stepped in one
        process (sitl.in_process) compute it once a step, not once each."""
        key = (spec, air_seed)
        air = _AIRS.get(key)
        if air is None:
            if len(_AIRS) > 16:
                _AIRS.clear()
            air = _AIRS[key] = cls(spec, air_seed)
        return air

    def turbulence(self, t: float) -> tuple[float, float]:
        """(north, east) m/s at wall time ``t``."""
        if not self.tones:
            return 0.0, 0.0
        if self._last is not None and self._last[0] == t:
            return self._last[1]
        value = tuple(sum(a * math.sin(w * t + ph) for w, a, ph in axis) for axis in self.tones)
        self._last = (t, value)
        return value

    def gusts_in(self, bucket: int) -> list[tuple[float, float, float, float]]:
        """(start wall s, duration s, peak m/s, toward deg) of the gusts starting in that minute."""
        if bucket not in self._gusts:
            out = []
            spec = self.spec
            if spec.gust is not None and spec.gust > spec.speed:
                r = random.Random(f"gust-{self.seed}-{bucket}")
                t = bucket * GUST_BUCKET_S + r.expovariate(1.0 / GUST_INTERVAL_S)
                while t < (bucket + 1) * GUST_BUCKET_S:
                    out.append((t, r.uniform(*GUST_DURATION_S), r.uniform(0.5, 1.0) * (spec.gust - spec.speed),
                                spec.toward_deg + r.uniform(-15.0, 15.0)))
                    t += r.expovariate(1.0 / GUST_INTERVAL_S)
            if len(self._gusts) > 8:
                self._gusts.clear()
            self._gusts[bucket] = out
        return self._gusts[bucket]

    def gust(self, t: float) -> tuple[float, float]:
        """(north, east) m/s of the discrete gusts at wall time ``t``."""
        b = int(math.floor(t / GUST_BUCKET_S))
        best, toward_best = 0.0, 0.0
        for bucket in (b - 1, b):
            for start, dur, peak, toward in self.gusts_in(bucket):
                if start <= t < start + dur:
                    g = 0.5 * peak * (1.0 - math.cos(2.0 * math.pi * (t - start) / dur))
                    if g > best:  # overlapping gusts: the strongest, so no peak exceeds the stated gust
                        best, toward_best = g, toward
        d = math.radians(toward_best)
        return best * math.cos(d), best * math.sin(d)


_AIRS: dict[tuple[WindSpec, int], Air] = {}


class Wind:
    """One vehicle's wind: the shared :class:`Air` plus its own fault gusts."""

    def __init__(self, spec: WindSpec, air_seed: int = 0, wall=time.time):
        self.spec, self.wall = spec, wall
        self.air = Air.shared(spec, air_seed)
        self.fault_gust: tuple[float, float, float] | None = None  # (vn, ve, until s)

    def add_gust(self, mps: float, toward_deg: float, until: float) -> None:
        d = math.radians(toward_deg)
        self.fault_gust = (mps * math.cos(d), mps * math.sin(d), until)

    def at_wall(self, t: float) -> tuple[float, float]:
        """The shared air's wind (north, east) m/s at wall time ``t`` (no fault gust)."""
        d = math.radians(self.spec.toward_deg)
        tn, te = self.air.turbulence(t)
        gn, ge = self.air.gust(t)
        return self.spec.speed * math.cos(d) + tn + gn, self.spec.speed * math.sin(d) + te + ge

    def sample(self, now: float, dt: float) -> tuple[float, float]:
        """The wind (north, east) m/s; ``now`` is the vehicle's clock (for fault gusts)."""
        wn, we = self.at_wall(self.wall())
        if self.fault_gust and now < self.fault_gust[2]:
            wn, we = wn + self.fault_gust[0], we + self.fault_gust[1]
        return wn, we
