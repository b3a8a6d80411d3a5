"""Test helpers: a simulated fleet on loopback and the real mavsdk client connected to it."""

from __future__ import annotations

import asyncio
import csv
import time
from dataclasses import dataclass

from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from sitl.fleet import SimFleet, VehicleSpec, free_udp_ports

HOME = (-33.8758, 151.1915, 20.0, 0.0)


def make_fleet(n: int, tmp_path, **kw) -> SimFleet:
    ports = free_udp_ports(n)
    specs = [VehicleSpec(sysid=i + 1, home=(HOME[0] + i * 4.5e-5, HOME[1], HOME[2], 0.0), gcs_port=ports[i], slot=i,
                         truth_log=str(tmp_path / f"truth-{i + 1}.csv")) for i in range(n)]
    kw.setdefault("ready_delay", 1.0)
    return SimFleet(specs, **kw)


@dataclass
class Vehicle:
    sysid: int
    system: object
    telemetry: TelemetryAsync
    action: ActionAsync
    offboard: OffboardAsync
    param: ParamAsync


async def connect(fleet: SimFleet, timeout: float = 15.0) -> tuple[Mavsdk, dict[int, Vehicle]]:
    """One Mavsdk (GCS sysid 255) with one connection per vehicle; returns vehicles by sysid."""
    m = Mavsdk(Configuration.create_manual(255, 190, True))
    for s in fleet.specs:
        await m.add_any_connection(f"udpin://127.0.0.1:{s.gcs_port}")
    deadline = time.monotonic() + timeout
    found: dict[int, Vehicle] = {}
    while time.monotonic() < deadline and len(found) < len(fleet.specs):
        for sy in await m.get_systems():
            sid = await sy.get_system_id()
            if sid not in found:
                found[sid] = Vehicle(sid, sy, TelemetryAsync(sy), ActionAsync(sy), OffboardAsync(sy), ParamAsync(sy))
        await asyncio.sleep(0.1)
    return m, found


async def wait_for(pred, timeout: float, period: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = await pred()
        if v:
            return v
        await asyncio.sleep(period)
    return None


def read_truth(path) -> list[dict]:
    with open(path) as fh:
        return [{k: (float(v) if k not in ("mode",) else v) for k, v in row.items()} for row in csv.DictReader(fh)]
