"""The vehicles' GCS failsafe under overheads: FS_GCS_ENABLE 7 ("Brake or Land": brake and hover,
for the pilot) through the return proof's brake windows, the mission's own value (RTL) outside.

ArduCopter reads FS_GCS_ENABLE when its GCS failsafe fires (``Copter::failsafe_gcs_on_event``),
so what counts is the value a vehicle holds when the GCS falls silent.  A GCS lost while the
formation passes under a bridge deck would otherwise leave each vehicle, after its GUID_TIMEOUT
run-on, climbing into the deck on its own RTL (:func:`planning.return_proof.brake_windows`).

``LEAD_S`` (plan seconds) before a window opens the GCS writes 7 to every vehicle it controls and
reads it back; a vehicle that does not hold 7 when the window opens aborts the mission (rule
``overhead_failsafe``): the GCS's own return is proven there, that vehicle's own would not be.
When the window closes the mission's value is written back, and again before the GCS's own
return climbs or the GCS hands the vehicles over, so a failsafe after that takes them home.
Each write is a ``gcs_failsafe`` event (vehicle, value asked, value held, plan clock).
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING, Callable

from planning.return_proof import FS_BRAKE

from ..tasks import with_timeout

if TYPE_CHECKING:  # the link itself (and MAVSDK) only where a flight opens one
    from ..link.vehicle_core import VehicleCore

LEAD_S = 4.0     # plan s: the brake value is written this long before a window opens
WRITE_S = 5.0    # s: one parameter write or read-back


class OverheadFailsafe:
    """Switches FS_GCS_ENABLE through ``windows`` (plan-time (start, end) pairs, s).

    ``log(kind, **fields)`` logs an event; ``abort(reason, sysids)`` starts the mission's abort
    (and returns at once)."""

    def __init__(self, windows, normal: int, log: Callable[..., None], abort: Callable[[str, list[int]], None]):
        self.windows = [tuple(w) for w in windows]
        self.normal = int(normal)
        self._log, self._abort = log, abort
        self.held: dict[int, int | None] = {}   # sysid -> FS_GCS_ENABLE read back (None: unknown)
        self._stage = [0] * len(self.windows)    # 0 idle, 1 brake asked, 2 window open, 3 restored
        self._tasks: set[asyncio.Task] = set()

    @property
    def active(self) -> bool:
        return bool(self.windows)

    def set_windows(self, windows) -> None:
        """The windows of the proof the flight flies with (preflight's, on the vehicles' own values)."""
        self.windows = [tuple(w) for w in windows]
        self._stage = [0] * len(self.windows)

    def brakes(self, sysid: int) -> bool:
        """True if the vehicle was last read holding the brake value."""
        return self.held.get(sysid) == FS_BRAKE

    def on_clock(self, clock: float, vehicles: list[VehicleCore]) -> None:
        """Called every setpoint tick with the plan clock (s): starts the writes, checks them."""
        for i, (a, b) in enumerate(self.windows):
            stage = self._stage[i]
            if stage == 0 and clock >= a - LEAD_S:
                self._stage[i] = 1
                self._spawn(self.write(vehicles, FS_BRAKE, clock, f"brake window {a:.1f}-{b:.1f} s"))
            elif stage == 1 and clock >= a:
                self._stage[i] = 2
                bad = [v for v in vehicles if not self.brakes(v.sysid)]
                if bad:
                    names = ", ".join(f"{v.state.label} (holds {self.held.get(v.sysid)})" for v in bad)
                    self._abort(f"{names}: FS_GCS_ENABLE is not {FS_BRAKE} (brake) as the formation passes under "
                                f"an overhead (plan {a:.1f}-{b:.1f} s); a lost GCS there would leave the vehicle "
                                "climbing into it on its own RTL", [v.sysid for v in bad])
            elif stage == 2 and clock >= b:
                self._stage[i] = 3
                self._spawn(self.write(vehicles, self.normal, clock, "brake window closed"))

    async def restore(self, vehicles: list[VehicleCore], clock: float, why: str) -> None:
        """The mission's value back on every vehicle still holding the brake value."""
        todo = [v for v in vehicles if self.held.get(v.sysid) not in (None, self.normal)]
        if todo:
            await self.write(todo, self.normal, clock, why)

    def restore_soon(self, vehicles: list[VehicleCore], clock: float, why: str) -> None:
        """:meth:`restore` in the background (a return does not wait for the writes)."""
        self._spawn(self.restore(vehicles, clock, why))

    def brake_soon(self, vehicles: list[VehicleCore], clock: float, why: str) -> None:
        """FS_GCS_ENABLE 7 (brake) in the background on every vehicle not known to hold it."""
        todo = [v for v in vehicles if not self.brakes(v.sysid)]
        if todo:
            self._spawn(self.write(todo, FS_BRAKE, clock, why))

    async def write(self, vehicles: list[VehicleCore], value: int, clock: float, why: str) -> None:
        """Write FS_GCS_ENABLE = value to every vehicle at once and read each back."""
        await asyncio.gather(*(self._write_one(v, value, clock, why) for v in vehicles))

    async def _write_one(self, v: VehicleCore, value: int, clock: float, why: str) -> None:
        error = ""
        try:
            await with_timeout(v.set_param("FS_GCS_ENABLE", value), WRITE_S)
        except Exception as exc:  # noqa: BLE001 - a denied write times out in MAVSDK; the read-back says what it holds
            error = str(exc).split(";")[0] or type(exc).__name__
        try:
            _, cur = await with_timeout(v.get_param("FS_GCS_ENABLE"), WRITE_S)
            self.held[v.sysid] = int(round(cur))
        except Exception as exc:  # noqa: BLE001 - unknown: treated as not holding the value asked
            self.held[v.sysid] = None
            error = error or (str(exc) or type(exc).__name__)
        self._log("gcs_failsafe", sysid=v.sysid, vehicle=v.state.label, want=value, held=self.held[v.sysid],
                  clock=round(clock, 2), why=why, **({"error": error} if error else {}))

    def _spawn(self, coro) -> None:
        task = asyncio.get_running_loop().create_task(coro, name="overhead-failsafe")
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def close(self) -> None:
        """Cancel writes still under way (each has its own timeout anyway)."""
        for t in list(self._tasks):
            t.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)

    def summary(self) -> dict:
        return {"windows_s": [[round(a, 2), round(b, 2)] for a, b in self.windows],
                "held": {str(s): v for s, v in self.held.items()}}
