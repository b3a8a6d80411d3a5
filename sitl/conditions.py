"""The day's conditions a rehearsal flies in: wind, GNSS receiver class, battery at take-off.

One value for both vehicle sides: :meth:`Conditions.vehicle_args` for the simulated vehicles
(:mod:`sitl.vehicle`), :meth:`Conditions.ardupilot_params` for real ArduPilot SITL (its own
SIM_* parameters), and :meth:`Conditions.cli_args` to say them again on a command line (a
rehearsal's replay command).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .gnss import GNSS_CLASSES
from .wind import CALM, WindSpec, parse_wind

BATTERY_MIN_PCT = 10.0

# SIM_GPS1_ACC (m): the accuracy ArduPilot SITL's simulated GPS *reports* for each GNSS class; its
# positions keep no horizontal error whatever the class (the simulated fleet's receivers do)
ARDUPILOT_GPS_ACC = {"ideal": 0.03, "standalone": 1.2, "dgps": 0.7}
WIND_FULL_ALT_M = 1.0  # m above the ground from which ArduPilot SITL's wind blows at full speed (below: square law)


class ConditionsError(ValueError):
    """Conditions that cannot be set; the message names the option, the value and why."""


def parse_battery(text) -> float:
    """``--battery PCT``: the charge every vehicle takes off with, percent (10 to 100)."""
    try:
        pct = float(text)
    except (TypeError, ValueError):
        raise ConditionsError(f"--battery {text!r}: expected a percentage, e.g. --battery 60") from None
    if not math.isfinite(pct) or not BATTERY_MIN_PCT <= pct <= 100.0:
        raise ConditionsError(f"--battery {text}: must be {BATTERY_MIN_PCT:g} to 100 (percent charge at take-off)")
    return pct


@dataclass(frozen=True)
class Conditions:
    wind: WindSpec = field(default=CALM)
    gnss: str = "ideal"
    battery_pct: float = 100.0

    @classmethod
    def parse(cls, wind: str | None = None, gnss: str = "ideal", battery: str | float | None = None) -> "Conditions":
        if gnss not in GNSS_CLASSES:
            raise ConditionsError(f"--gnss {gnss!r}: one of {', '.join(GNSS_CLASSES)}")
        try:
            w = parse_wind(wind) if wind is not None else CALM
        except ValueError as exc:
            raise ConditionsError(str(exc)) from None
        return cls(w, gnss, parse_battery(battery) if battery is not None else 100.0)

    def vehicle_args(self) -> list[str]:
        return ["--wind", self.wind.to_spec(), "--gnss", self.gnss, "--battery", f"{self.battery_pct:g}"]

    def cli_args(self) -> list[str]:
        """The options of ``formation-gcs run --sim`` that set these conditions (defaults left out)."""
        out = []
        if self.wind != CALM:
            out += ["--wind", self.wind.to_spec()]
        if self.gnss != "ideal":
            out += ["--gnss", self.gnss]
        if self.battery_pct != 100.0:
            out += ["--battery", f"{self.battery_pct:g}"]
        return out

    def ardupilot_params(self) -> tuple[dict[str, float], list[str]]:
        """ArduPilot SITL parameters for these conditions, and notes on what it cannot model.

        SIM_WIND_DIR is where the wind comes from, like --wind.  SIM_WIND_T 0 with SIM_WIND_T_ALT
        1 m: the full speed from 1 m above the ground up (ArduPilot's default 60 m would weaken it
        where the formation flies), falling as the square root of height to none at the ground.
        With the full wind on a landed airframe (SIM_WIND_T 1) SITL adds its drag to the
        accelerometer but no ground friction to balance it, so ArduCopter's land detector (at
        most 1 m/s^2) never confirmed a landing: measured, all three vehicles sat armed in RTL
        after the three-gap mission in 6 m/s, refusing a GCS disarm.  It has
        no discrete gusts: their share goes into SIM_WIND_TURB (half the gust increment as one
        more sigma, so gusts reach about G at two sigma)."""
        if self.gnss not in ARDUPILOT_GPS_ACC:
            raise ConditionsError(f"--gnss {self.gnss}: ArduPilot SITL's simulated GPS takes "
                                  f"{', '.join(ARDUPILOT_GPS_ACC)} (RTK with corrections needs the simulated fleet)")
        if self.battery_pct != 100.0:
            raise ConditionsError(f"--battery {self.battery_pct:g}: ArduPilot SITL reports the charge left from what "
                                  "it has drawn since boot, always 100 % at start; rehearse a partial battery on the "
                                  "simulated fleet")
        w = self.wind
        notes = []
        turb = w.turb_sigma
        if w.gust is not None and w.gust > w.speed:
            turb = math.hypot(turb, (w.gust - w.speed) / 2.0)
            notes.append(f"ArduPilot SITL has no discrete gusts: gust={w.gust:g} is folded into SIM_WIND_TURB "
                         f"{turb:.2f} m/s")
        params = {"SIM_WIND_SPD": w.speed, "SIM_WIND_DIR": w.from_deg, "SIM_WIND_TURB": round(turb, 3),
                  "SIM_WIND_T": 0, "SIM_WIND_T_ALT": WIND_FULL_ALT_M, "SIM_GPS1_ACC": ARDUPILOT_GPS_ACC[self.gnss]}
        return params, notes

    def to_dict(self) -> dict:
        return {"wind": self.wind.to_dict(), "wind_spec": self.wind.to_spec(), "gnss": self.gnss,
                "battery_pct": self.battery_pct}
