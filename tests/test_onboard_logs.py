"""The vehicles' own on-board logs (issue 13, point 3): the simulated vehicle writes a real
DataFlash log and serves it over MAVLink's log protocol; ``formation-gcs logs download`` fetches
every vehicle's through MAVSDK's log-files plugin, also over a lossy link, and pymavlink's
DFReader reads what came."""

from __future__ import annotations

import collections
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from pymavlink import DFReader

from sitl.dataflash import LogStore, gps_week_ms

from .sitl_cli import ROOT, sitl_cli


def _read(path: Path) -> tuple[collections.Counter, list]:
    r = DFReader.DFReader_binary(str(path))
    counts, msgs = collections.Counter(), []
    while (m := r.recv_msg()) is not None:
        counts[m.get_type()] += 1
        msgs.append(m)
    return counts, msgs


def test_a_dataflash_log_reads_back_with_dfreader(tmp_path):
    store = LogStore(tmp_path)
    log = store.new_log()
    log.write("PARM", 10, "LAND_SPEED", 50.0)
    log.write("MODE", 20, 4, 4, 1)
    log.write("ARM", 30, 1, 0)
    log.write("MSG", 40, "Arming motors")
    now = time.time()
    for k in range(30):
        wk, ms = gps_week_ms(now + 0.1 * k)
        log.write("GPS", 100 + 100000 * k, 6, ms, wk, 14, -338753359, 1511913331, 12.5, 0.03)
        log.write("POS", 100 + 100000 * k, -338753359, 1511913331, 12.5, 1.5)
    log.write("BAT", 3000000, 16.1, 18.0, 87)
    log.close()
    assert [p.name for p in store.logs()] == ["1.BIN"] and store.new_log().path.name == "2.BIN"
    counts, msgs = _read(tmp_path / "1.BIN")
    assert counts["GPS"] == 30 and counts["POS"] == 30 and counts["PARM"] == counts["MODE"] == counts["BAT"] == 1
    msg = next(m for m in msgs if m.get_type() == "MSG")
    assert msg.Message == "Arming motors"
    pos = next(m for m in msgs if m.get_type() == "POS")
    assert abs(pos.Lat + 33.8753359) < 1e-9 and abs(pos.Lng - 151.1913331) < 1e-9
    gps = [m for m in msgs if m.get_type() == "GPS"]
    assert abs(gps[-1]._timestamp - (now + 2.9)) < 1.0  # the GPS week/ms put the log on UTC


@pytest.mark.slow
def test_logs_download_from_the_simulated_fleet_over_a_lossy_link(tmp_path):
    fleet_file = tmp_path / "fleet.yaml"
    out = tmp_path / "logs"
    with sitl_cli(ROOT / "missions" / "bridge-alignment.yaml", fleet_file, "--ready-delay", "1",
                  "--inject", "packet-loss:1@0+120,pct=10"):
        assert fleet_file.exists(), "the simulated fleet never became ready"
        time.sleep(4.0)  # some seconds of log
        cmd = [sys.executable, "-m", "gcs.cli", "logs", "download", "--fleet", str(fleet_file), "--out", str(out)]
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=180)
        assert p.returncode == 0, p.stdout + p.stderr
        again = subprocess.run(cmd + ["--last"], cwd=ROOT, capture_output=True, text=True, timeout=180)
    homes = {v["name"]: v for v in yaml.safe_load(fleet_file.read_text())["vehicles"]}
    for name in homes:
        path = out / name / "1.BIN"
        assert f"{name}: {path}" in p.stdout
        counts, msgs = _read(path)
        assert counts["PARM"] > 20 and counts["GPS"] >= 20 and counts["POS"] >= 20 and counts["BAT"] >= 2, counts
        assert counts["MODE"] >= 1 and counts["ARM"] >= 1
        assert not list((out / name).glob("*.part"))
    # what the vehicle was when it wrote it: its own system id among its parameters
    sysid = {m.Name: m.Value for m in _read(out / "sim-2" / "1.BIN")[1] if m.get_type() == "PARM"}
    assert sysid.get("MAV_SYSID", sysid.get("SYSID_THISMAV")) == 2
    # the second run finds nothing new to fetch... or only what the log grew by (it is being written)
    assert again.returncode == 0, again.stderr
