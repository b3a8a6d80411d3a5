"""RTK corrections benchmark: throughput and latency from the caster to the vehicles, and the GCS
CPU with corrections flowing beside the figure without them.

    python benchmarks/rtk.py [--rate 4] [--seconds 30]

Three simulated vehicles with RTK receivers sit on the ground; the simulated base's NTRIP caster
sends ``--rate`` epochs per second (MSM4 x 4 constellations + 1006: about 580 bytes an epoch).
The GCS connects (the real FleetLink, MAVSDK), streams telemetry for ``--seconds`` without
corrections, then the same time with the NTRIP client feeding every vehicle through MAVSDK's RTK
plugin.  The caster logs each frame's CRC and send time, each vehicle each whole frame's CRC and
arrival time (CLOCK_MONOTONIC, shared by the processes of one machine), so the latency is caster
send -> vehicle's receiver, through pygnssutils, the GCS and GPS_RTCM_DATA.  Targets (issue):
>= 2 kB/s to each of the 3 vehicles, p99 latency < 100 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.rtk.corrections import CorrectionsFeed, parse_source  # noqa: E402
from gcs.link.fleet_file import parse_fleet  # noqa: E402
from gcs.link.fleet_link import FleetLink  # noqa: E402
from planning.frames import LocalFrame  # noqa: E402
from sitl.fleet import SimFleet, VehicleSpec, free_udp_ports  # noqa: E402

HOME = (-33.8758, 151.1915, 20.0)


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def read_log(path: Path) -> dict[str, list[float]]:
    """CRC -> every time a frame with it was logged (a repeated station frame has one CRC)."""
    out: dict[str, list[float]] = {}
    for line in path.read_text().splitlines():
        crc, t = line.split(",")
        out.setdefault(crc, []).append(float(t))
    return out


def latencies_ms(sent: dict[str, list[float]], received: dict[str, list[float]]) -> np.ndarray:
    """Each arrival against the latest send of the same frame before it (ms)."""
    out = []
    for crc, arrivals in received.items():
        sends = np.array(sorted(sent.get(crc, [])))
        for t in arrivals:
            before = sends[sends <= t]
            if before.size:
                out.append((t - before[-1]) * 1000)
    return np.array(out)


async def main(rate: float, seconds: float) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="rtk-bench-"))
    ports = free_udp_ports(3)
    specs = [VehicleSpec(sysid=i + 1, home=(HOME[0] + i * 4.5e-5, HOME[1], HOME[2], 0.0), gcs_port=ports[i], slot=i)
             for i in range(3)]
    fleet = SimFleet(specs, ready_delay=1.0, gnss="rtk", rtk_base_at=HOME,
                     vehicle_args=["--rtcm-log", str(tmp / "rx-{sysid}.csv")],
                     base_args=["--rate", str(rate), "--sent-log", str(tmp / "sent.csv")])
    with fleet:
        assert fleet.wait_ready(30) == [], "fleet did not start"
        cfg = parse_fleet(fleet.fleet_dict())
        async with FleetLink(cfg, LocalFrame(*HOME)) as link:
            await link.wait_telemetry(15)
            await asyncio.sleep(2.0)
            c0, w0 = cpu_s(), time.monotonic()
            await asyncio.sleep(seconds)
            cpu_without = (cpu_s() - c0) / (time.monotonic() - w0) * 100

            sent_bytes = {"n": 0}

            async def send(data: bytes) -> None:
                sent_bytes["n"] += len(data)
                await link.send_rtcm(data)

            feed = CorrectionsFeed(parse_source(cfg.rtk), send, position=lambda: HOME)
            task = asyncio.create_task(feed.run())
            assert await feed.wait_first(10) is None
            await asyncio.sleep(1.0)
            c0, w0, b0 = cpu_s(), time.monotonic(), sent_bytes["n"]
            await asyncio.sleep(seconds)
            wall = time.monotonic() - w0
            cpu_with = (cpu_s() - c0) / wall * 100
            per_vehicle = (sent_bytes["n"] - b0) / wall
            fixes = {s: st.fix_type for s, st in link.states.items()}
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
    sent = read_log(tmp / "sent.csv")
    print(f"RTK corrections, 3 vehicles, caster at {rate:g} epochs/s, {seconds:.0f} s each way (logs in {tmp})")
    print(f"  feed: {feed.stats.frames} frames, {feed.stats.frames_bad} bad, rate {feed.stats.rate():.0f} B/s, "
          f"types {dict(sorted(feed.stats.msg_types.items()))}, station {feed.stats.station_id}")
    print(f"  throughput to each vehicle: {per_vehicle:.0f} B/s ({per_vehicle / 1024:.2f} kB/s; target >= 2 kB/s)")
    all_lat = []
    for s in (1, 2, 3):
        rx = read_log(tmp / f"rx-{s}.csv")
        lat = latencies_ms(sent, rx)
        copies = sum(len(v) for v in rx.values()) / max(len(rx), 1)
        all_lat.append(lat)
        print(f"  vehicle {s}: {lat.size} frames received ({copies:.2f} copies of each), latency p50 {np.percentile(lat, 50):.1f} ms, "
              f"p99 {np.percentile(lat, 99):.1f} ms, max {lat.max():.1f} ms; fix type now {fixes[s]}")
    lat = np.concatenate(all_lat)
    print(f"  all vehicles: latency p99 {np.percentile(lat, 99):.1f} ms (target < 100 ms)")
    print(f"  GCS CPU (telemetry of 3 vehicles): {cpu_without:.1f} % of a core without corrections, "
          f"{cpu_with:.1f} % with them (ratio {cpu_with / max(cpu_without, 1e-6):.2f})")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=4.0, help="caster epochs per second")
    ap.add_argument("--seconds", type=float, default=30.0)
    a = ap.parse_args()
    asyncio.run(main(a.rate, a.seconds))
