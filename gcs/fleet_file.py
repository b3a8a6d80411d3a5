"""The fleet file: which vehicles to fly, how to reach them and which formation slot each takes.

::

    gcs_sysid: 255            # MAVLink system id of this GCS (the vehicles' SYSID_MYGCS / MAV_GCS_SYSID)
    vehicles:
      - {name: solo-1, sysid: 1, url: "udpin://0.0.0.0:14551", slot: 0}
      - {name: solo-2, sysid: 2, url: "udpin://0.0.0.0:14552", slot: 1, control: "127.0.0.1:15552"}

``slot`` n flies the mission's UAV n+1.  ``control`` (simulated vehicles only) is the fault
injection socket.  ``rtk`` (optional) is the RTK corrections source sent to every vehicle
(:mod:`gcs.corrections`: ``ntrip://USER:PASS@HOST:PORT/MOUNT``, ``tcp:``, ``serial:``, ``file:``);
``rtk_control`` the fault socket of a simulated base station.  Errors are :class:`planning.mission.MissionError` values naming the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from planning.mission import MissionError, MissionProblem, load_yaml_file

KIND = "fleet file"


class FleetVehicle(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, max_length=32)]
    sysid: Annotated[int, Field(ge=1, le=254)]
    url: Annotated[str, Field(pattern=r"^(udpin|udpout|udp|tcpin|tcpout|tcp|serial)://")]
    slot: Annotated[int, Field(ge=0)]
    control: str | None = None
    truth_log: str | None = None


class FleetConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    gcs_sysid: Annotated[int, Field(ge=1, le=255)] = 255
    vehicles: Annotated[list[FleetVehicle], Field(min_length=1)]
    rtk: str | None = None
    rtk_control: str | None = None

    @model_validator(mode="after")
    def _rtk_source(self):
        if self.rtk is not None:
            from .corrections import CorrectionsError, parse_source

            try:
                parse_source(self.rtk)
            except CorrectionsError as exc:
                raise ValueError(f"rtk: {str(exc).replace('--rtk ', '', 1)}") from None
        return self

    @model_validator(mode="after")
    def _unique(self):
        for key in ("sysid", "slot", "name", "url"):
            vals = [getattr(v, key) for v in self.vehicles]
            dup = {x for x in vals if vals.count(x) > 1}
            if dup:
                raise ValueError(f"vehicles: {key} must be unique, repeated: {sorted(dup)}")
        if self.gcs_sysid in {v.sysid for v in self.vehicles}:
            raise ValueError(f"gcs_sysid {self.gcs_sysid} is also a vehicle's sysid")
        return self

    def by_slot(self) -> list[FleetVehicle]:
        return sorted(self.vehicles, key=lambda v: v.slot)

    def check_formation(self, n_uavs: int, source: str = "fleet") -> None:
        """Raise MissionError unless the slots are exactly 0..n_uavs-1."""
        slots = sorted(v.slot for v in self.vehicles)
        if slots != list(range(n_uavs)):
            raise MissionError(source, [MissionProblem(
                field="vehicles[].slot", value=slots,
                rule=f"the mission's formation has {n_uavs} UAVs: slots must be exactly 0..{n_uavs - 1}")], KIND)


def parse_fleet(data, source: str = "<fleet>") -> FleetConfig:
    try:
        return FleetConfig.model_validate(data)
    except ValidationError as exc:
        problems = []
        for e in exc.errors():
            loc = ".".join(str(x) for x in e["loc"])
            # a whole-file rule (unique sysids, ...) names the rule, not the whole file as its value
            value = e.get("input") if loc else None
            problems.append(MissionProblem(field=loc or "(top level)", value=value,
                                           rule=e["msg"].removeprefix("Value error, ")))
        raise MissionError(source, problems, KIND) from None


def load_fleet(path: str | Path) -> FleetConfig:
    """Read and validate a fleet file; every error is a :class:`MissionError` saying "fleet file"."""
    path = Path(path)
    return parse_fleet(load_yaml_file(path, KIND), str(path))
