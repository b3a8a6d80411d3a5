"""The fleet file: which vehicles to fly, how to reach them and which formation slot each takes.

::

    gcs_sysid: 255            # MAVLink system id of this GCS (the vehicles' SYSID_MYGCS / MAV_GCS_SYSID)
    vehicles:
      - {name: solo-1, sysid: 1, url: "udpin://0.0.0.0:14551", slot: 0}
      - {name: solo-2, sysid: 2, url: "udpin://0.0.0.0:14552", slot: 1, control: "127.0.0.1:15552"}

``slot`` n flies the mission's UAV n+1.  ``sysid`` is the system id the vehicle answers as on
its own link; several vehicles may share one (stock 3DR Solos all answer as 1) when each has a
link of its own.  Inside the GCS every vehicle then has a fleet-unique id
(:attr:`FleetVehicle.sysid` after loading; the file's id is :attr:`FleetVehicle.wire_sysid`),
which the link adapter (:mod:`gcs.link.link_adapter`) maps to the vehicle's own id on its wire.
``mavlink`` (1, 2 or auto, the default: what the vehicle's frames say) is the MAVLink version
its link speaks; ``interface`` binds its link to one network interface (three Solos behind three
controllers' Wi-Fi share their addresses).  ``control`` (simulated vehicles only) is the fault
injection socket.  ``rtk`` (optional) is the RTK corrections source sent to every vehicle
(:mod:`gcs.rtk.corrections`: ``ntrip://USER:PASS@HOST:PORT/MOUNT``, ``tcp:``, ``serial:``, ``file:``);
``rtk_control`` the fault socket of a simulated base station.  ``key`` (optional, relative to
the fleet file) is the vehicle's MAVLink 2 signing key file (:mod:`gcs.link.signing_keys`; made by
``formation-gcs keys new``): preflight installs it and the link is signed from then on.
``memory://N`` is a simulated vehicle stepped in the GCS's own process on simulated time
(``run --sim --fast``: :mod:`gcs.sim.in_process_fleet`); only that run's link reaches it.  Errors are :class:`planning.mission.MissionError` values naming the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator, model_validator

from planning.mission_files import load_yaml_file
from planning.problems import MissionError, MissionProblem

KIND = "fleet file"


class FleetVehicle(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, max_length=32)]
    sysid: Annotated[int, Field(ge=1, le=254)]
    url: Annotated[str, Field(pattern=r"^(udpin|udpout|udp|tcpin|tcpout|tcp|serial|memory)://")]
    slot: Annotated[int, Field(ge=0)]
    control: str | None = None
    truth_log: str | None = None
    images: str | None = None  # a simulated vehicle's camera card: the folder its pictures are written to
    mavlink: Literal[1, 2, "auto"] = "auto"
    interface: Annotated[str, Field(min_length=1, max_length=15)] | None = None
    key: Annotated[str, Field(min_length=1)] | None = None  # its signing key file (gcs.link.signing_keys)
    _wire_sysid: int | None = PrivateAttr(default=None)
    _key: bytes | None = PrivateAttr(default=None)

    def key_path(self, base: Path | None) -> Path | None:
        """The ``key`` file's path, relative to ``base`` (the fleet file's folder; the working
        folder when None), or None when the vehicle has no key."""
        if self.key is None:
            return None
        path = Path(self.key).expanduser()
        return path if path.is_absolute() else (base or Path.cwd()) / path

    @property
    def signing_key(self) -> bytes | None:
        """The secret key read from ``key`` at load (None: the vehicle is flown unsigned)."""
        return self._key

    @field_validator("interface")
    @classmethod
    def _interface_exists(cls, name):
        from .adapter_leg import interface_exists

        if name is not None and not interface_exists(name):
            raise ValueError(f"no network interface {name!r} on this machine")
        return name

    @property
    def wire_sysid(self) -> int:
        """The system id the vehicle answers as on its own link (the fleet file's ``sysid``)."""
        return self.sysid if self._wire_sysid is None else self._wire_sysid

    @property
    def mavlink_version(self) -> str:
        """"1", "2" or "auto"."""
        return str(self.mavlink)

    @property
    def label(self) -> str:
        """How the GCS names the vehicle: its name and own system id, and its link where the
        system id alone does not tell it from another vehicle."""
        if self._wire_sysid is None:
            return f"{self.name} (sysid {self.sysid})"
        return f"{self.name} (sysid {self.wire_sysid} at {self.url}{' on ' + self.interface if self.interface else ''})"


class FleetConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    gcs_sysid: Annotated[int, Field(ge=1, le=255)] = 255
    vehicles: Annotated[list[FleetVehicle], Field(min_length=1)]
    rtk: str | None = None
    rtk_control: str | None = None

    @model_validator(mode="after")
    def _rtk_source(self):
        if self.rtk is not None:
            from ..rtk.corrections import CorrectionsError, parse_source

            try:
                parse_source(self.rtk)
            except CorrectionsError as exc:
                raise ValueError(f"rtk: {str(exc).replace('--rtk ', '', 1)}") from None
        return self

    @model_validator(mode="after")
    def _unique(self):
        for key in ("slot", "name"):
            vals = [getattr(v, key) for v in self.vehicles]
            dup = {x for x in vals if vals.count(x) > 1}
            if dup:
                raise ValueError(f"vehicles: {key} must be unique, repeated: {sorted(dup)}")
        links = [(v.url, v.interface) for v in self.vehicles]
        dup = sorted({u for u, i in links if links.count((u, i)) > 1})
        if dup:
            raise ValueError(f"vehicles: two vehicles on the same url {', '.join(dup)} (each vehicle needs a link of "
                             "its own: another port, or another network interface)")
        if self.gcs_sysid in {v.sysid for v in self.vehicles}:
            raise ValueError(f"gcs_sysid {self.gcs_sysid} is also a vehicle's sysid")
        return self

    @model_validator(mode="after")
    def _link_ids(self):
        """Vehicles sharing a system id keep it on their wire and get a fleet-unique one inside
        the GCS: the first (by slot) keeps its own, each other the smallest id no vehicle and
        not the GCS uses."""
        ids = [v.sysid for v in self.vehicles]
        if len(set(ids)) == len(ids):
            return self
        taken = set(ids) | {self.gcs_sysid}
        seen: set[int] = set()
        out = {}
        for v in sorted(self.vehicles, key=lambda v: v.slot):
            own = v.sysid
            link = own
            if own in seen:
                link = next(i for i in range(1, 255) if i not in taken)
                taken.add(link)
            seen.add(own)
            moved = v.model_copy(update={"sysid": link})
            moved._wire_sysid = own
            moved._key = v._key
            out[v.name] = moved
        object.__setattr__(self, "vehicles", [out[v.name] for v in self.vehicles])
        return self

    @property
    def shares_sysids(self) -> bool:
        """Whether some vehicles answer as the same system id (each is then told by its link)."""
        return any(v._wire_sysid is not None for v in self.vehicles)

    def by_slot(self) -> list[FleetVehicle]:
        return sorted(self.vehicles, key=lambda v: v.slot)

    def check_formation(self, n_uavs: int, source: str = "fleet") -> None:
        """Raise MissionError unless the slots are exactly 0..n_uavs-1."""
        slots = sorted(v.slot for v in self.vehicles)
        if slots != list(range(n_uavs)):
            raise MissionError(source, [MissionProblem(
                field="vehicles[].slot", value=slots,
                rule=f"the mission's formation has {n_uavs} UAVs: slots must be exactly 0..{n_uavs - 1}")], KIND)


def parse_fleet(data, source: str = "<fleet>", base: Path | None = None, read_keys: bool = True) -> FleetConfig:
    """Validate a fleet file's data; ``key`` paths are relative to ``base`` (the fleet file's
    folder; the working folder when None) and each key is read here (gcs.link.signing_keys) unless
    ``read_keys`` is False (``keys new``: they need not exist yet)."""
    try:
        cfg = FleetConfig.model_validate(data)
    except ValidationError as exc:
        problems = []
        for e in exc.errors():
            loc = ".".join(str(x) for x in e["loc"])
            # a whole-file rule (unique sysids, ...) names the rule, not the whole file as its value
            value = e.get("input") if loc else None
            problems.append(MissionProblem(field=loc or "(top level)", value=value,
                                           rule=e["msg"].removeprefix("Value error, ")))
        raise MissionError(source, problems, KIND) from None
    if read_keys:
        _read_keys(cfg, data, source, base)
    return cfg


def _read_keys(cfg: FleetConfig, data, source: str, base: Path | None) -> None:
    from .signing_keys import KeyFileError, read_key

    order = {v.get("name"): i for i, v in enumerate(data.get("vehicles", []))} if isinstance(data, dict) else {}
    for v in cfg.vehicles:
        path = v.key_path(base)
        if path is None:
            continue
        try:
            v._key = read_key(path)
        except KeyFileError as exc:
            raise MissionError(source, [MissionProblem(field=f"vehicles.{order.get(v.name, '?')}.key", value=v.key,
                                                       rule=str(exc))], KIND) from None


def load_fleet(path: str | Path, read_keys: bool = True) -> FleetConfig:
    """Read and validate a fleet file; every error is a :class:`MissionError` saying "fleet file"."""
    path = Path(path)
    return parse_fleet(load_yaml_file(path, KIND), str(path), base=path.resolve().parent, read_keys=read_keys)


class ConnectionOpenError(ValueError):
    """A vehicle's connection URL that MAVSDK cannot open (a port in use, a missing serial
    device); the message names the vehicle and the URL."""
