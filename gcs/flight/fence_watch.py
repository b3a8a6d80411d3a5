"""The vehicles' own fences in flight and after: what each vehicle's fence did, and the fence
left or disabled at the end as the mission says (``execution.fence.at_end``).

A breach is the vehicle's own business (its FENCE_ACTION: RTL or LAND, which no GCS command
undoes on a runaway vehicle); the GCS hears it as the firmware's STATUSTEXT ("Polygon fence
breached", "Max Alt fence breached", "Fence breach cleared"), sees it in FENCE_STATUS, logs it
as a ``fence_breach`` event with the mission clock and the mode the vehicle went to, and says it
in the summary and in the vehicle's result line.
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING, Callable

from planning.fence import FencePlan

from ..link.vehicle_state import VehicleState
from ..tasks import with_timeout
from . import flight_time

if TYPE_CHECKING:  # the link itself (and MAVSDK) only where a flight opens one
    from ..link.fleet_core import FleetCore

MODE_AFTER_S = 3.0  # s after the breach text within which the vehicle's new mode is taken as its action


class FenceWatch:
    """Listens to the fleet's STATUSTEXT for fence breaches; ``log(kind, **fields)`` logs an
    event; ``clock()`` gives (mission clock, mission time or None)."""

    def __init__(self, link: FleetCore, fence: FencePlan | None, at_end: str, log: Callable[..., None],
                 clock: Callable[[], tuple[float, float | None]]):
        self.link, self.fence, self.end_setting, self._log, self._clock = link, fence, at_end, log, clock
        self.breaches: list[dict] = []
        self.at_end: dict[int, str] = {}
        self._tasks: set[asyncio.Task] = set()
        link.statustext_listeners.append(self._on_text)

    def _on_text(self, st: VehicleState, severity: str, text: str) -> None:
        low = text.lower()
        if "fence" not in low or ("breached" not in low and "breach cleared" not in low):
            return
        clock, mt = self._clock()
        rec = {"sysid": st.sysid, "vehicle": st.label, "text": text, "cleared": "cleared" in low,
               "clock": round(clock, 2), "mission_t": None if mt is None else round(mt, 2), "time": flight_time.epoch(),
               "mode_before": st.mode, "enu": None if st.enu is None else [round(float(x), 2) for x in st.enu]}
        self.breaches.append(rec)
        self._log("fence_breach", **rec)
        if not rec["cleared"]:
            try:
                task = asyncio.get_running_loop().create_task(self._mode_after(st, rec), name="fence-mode")
            except RuntimeError:  # no loop (a text replayed outside the flight): the mode stays unknown
                return
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _mode_after(self, st: VehicleState, rec: dict) -> None:
        """The mode the vehicle is in once its fence action has had MODE_AFTER_S to show."""
        deadline = flight_time.now() + MODE_AFTER_S
        while flight_time.now() < deadline and st.mode == rec["mode_before"]:
            await asyncio.sleep(0.1)
        rec["mode_after"] = st.mode
        self._log("fence_action", sysid=rec["sysid"], vehicle=rec["vehicle"], mode=st.mode, text=rec["text"])

    def breached(self, sysid: int) -> list[dict]:
        return [b for b in self.breaches if b["sysid"] == sysid and not b["cleared"]]

    def describe(self, sysid: int) -> str:
        """' (after its own fence: ...)' for a vehicle whose fence acted, else ''."""
        got = self.breached(sysid)
        if not got:
            return ""
        b = got[0]
        when = f"mission t {b['mission_t']:.1f} s" if b["mission_t"] is not None else f"clock {b['clock']:.1f} s"
        then = f", then {b['mode_after']}" if b.get("mode_after") else ""
        return f" (its own fence: {b['text']} at {when}{then})"

    async def finish(self, sysids: list[int]) -> None:
        """``at_end: disable``: FENCE_ENABLE 0 and the polygon cleared on every vehicle that is on
        the ground and disarmed; the others keep theirs, and it is said.  ``keep``: nothing."""
        if self.fence is None:
            return
        if self.end_setting != "disable":
            self.at_end = {s: "kept" for s in sysids}
            return

        async def one(s: int) -> None:
            st = self.link.states[s]
            v = self.link.vehicles.get(s)
            if v is None or st.armed is not False:
                self.at_end[s] = "kept: not confirmed down and disarmed"
                return
            try:
                await with_timeout(v.set_param("FENCE_ENABLE", 0), 5.0)
                await v.clear_fence()
                self.at_end[s] = "disabled and cleared"
            except Exception as exc:  # noqa: BLE001 - said per vehicle; the fence stays as it was
                self.at_end[s] = f"NOT disabled: {str(exc) or type(exc).__name__}"

        await asyncio.gather(*(one(s) for s in sysids))
        self._log("fence_end", vehicles={str(k): v for k, v in self.at_end.items()})

    def summary(self) -> dict:
        return {"set": None if self.fence is None else self.fence.to_dict(),
                "described": None if self.fence is None else self.fence.describe(),
                "breaches": self.breaches, "at_end": {str(k): v for k, v in self.at_end.items()}}
