"""RTK corrections end to end with the real parts: pygnssutils' NTRIP client against the simulated
base's caster on 127.0.0.1 (NTRIP 1 and 2, GGA, 401, source table), real RTCM 3 frames (a
corrupted one dropped and counted), MAVSDK's RTK plugin carrying them as GPS_RTCM_DATA to a
simulated receiver that reaches RTK fixed and loses it when they stop; and the issue's three
flights on ground truth (issue: positions you can trust)."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs.rtk.corrections import CorrectionsFeed, parse_source
from planning.frames import LocalFrame
from sitl.fleet import send_control

from .cli_in_process import cli
from .gcs_helpers import SIM_FAST, mission_copy
from .sim_helpers import HOME, make_fleet
from .truth import common_grid, load_truth, min_separation

ROOT = Path(__file__).resolve().parents[1]


class Base:
    """The simulated base station (``python -m sitl.rtk_base``) as a test fixture."""

    def __init__(self, *args: str):
        from sitl.fleet import free_udp_ports

        self.control_port = free_udp_ports(1)[0]
        self.p = subprocess.Popen([sys.executable, "-m", "sitl.rtk_base", "--lat", str(HOME[0]), "--lon", str(HOME[1]),
                                   "--alt", str(HOME[2]), "--port", "0", "--control-port", str(self.control_port),
                                   *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.url = None
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            line = self.p.stdout.readline()
            if line.startswith("rtk base up: "):
                self.url = line.split(": ", 1)[1].strip()
            if "READY" in line:
                break
        assert self.url, "the simulated base did not start"
        self.port = int(self.url.rsplit(":", 1)[1].split("/")[0])

    def control(self, line: str) -> str:
        return send_control(f"127.0.0.1:{self.control_port}", line, 2.0)

    def stats(self) -> dict:
        return dict(kv.split("=") for kv in self.control("stats").split())

    def close(self) -> None:
        self.p.terminate()
        self.p.wait(5)


@pytest.fixture
def base():
    b = Base()
    yield b
    b.close()


async def _collect(url: str, seconds: float):
    sent: list[bytes] = []

    async def send(data: bytes) -> None:
        sent.append(data)

    feed = CorrectionsFeed(parse_source(url), send, position=lambda: (HOME[0], HOME[1], HOME[2]))
    task = asyncio.create_task(feed.run())
    why = await feed.wait_first(8.0)
    if why is None:
        await asyncio.sleep(seconds)
    task.cancel()
    try:
        await task
    except asyncio.CancelledError:
        pass
    return why, feed, sent


@pytest.mark.parametrize("version", ["1", "2"])
async def test_ntrip_client_streams_valid_frames_from_the_local_caster(base, version):
    why, feed, sent = await _collect(f"{base.url}?version={version}", 6.5)
    assert why is None
    st = feed.stats
    assert st.frames >= 20 and st.frames_bad == 0
    assert {1006, 1074, 1084, 1094, 1124} <= set(st.msg_types)
    assert st.station_id == 42 and st.rate() > 300
    assert all(len(b) <= 720 for b in sent) and sum(map(len, sent)) == st.bytes
    assert int(base.stats()["ggas"]) >= 1, "the VRS caster never got a GGA sentence"


async def test_wrong_credentials_unknown_mountpoint_and_no_caster_are_named(base):
    user_url = base.url.replace("sim:sim@", "sim:wrong@")
    why, _, _ = await _collect(user_url, 0)
    assert "401" in why and "credentials" in why and "wrong" not in why  # the password is never printed
    why, _, _ = await _collect(base.url.rsplit("/", 1)[0] + "/NOWHERE", 0)
    assert "'NOWHERE' is not in the caster's source table (it has: SIM)" in why
    why, _, _ = await _collect("ntrip://127.0.0.1:9/SIM", 0)
    assert "refused" in why.lower()
    why, _, _ = await _collect("serial:/dev/ttyNOSUCH0", 0)
    assert "serial device /dev/ttyNOSUCH0 does not exist" in why


async def test_corrupted_frames_are_dropped_and_counted():
    b = Base("--inject", "rtk-corrupt@0+60,pct=50")
    try:
        why, feed, sent = await _collect(b.url, 4.0)
    finally:
        b.close()
    assert why is None
    assert feed.stats.frames_bad >= 3 and feed.stats.frames >= 3
    from pyrtcm import RTCMReader

    for chunk in sent:  # whatever was passed on parses with a valid CRC
        for raw, msg in RTCMReader(__import__("io").BytesIO(chunk), quitonerror=2):
            assert msg is not None


async def test_corrections_reach_rtk_fixed_through_mavsdk_and_loss_falls_back(tmp_path, base):
    """The real chain: NTRIP client -> MAVSDK RTK plugin -> GPS_RTCM_DATA -> the simulated receiver."""
    from gcs.link.fleet_file import parse_fleet
    from gcs.link.fleet_link import FleetLink

    fleet = make_fleet(2, tmp_path, gnss="rtk")
    with fleet:
        assert fleet.wait_ready(20) == []
        cfg = parse_fleet(fleet.fleet_dict())
        async with FleetLink(cfg, LocalFrame(HOME[0], HOME[1], HOME[2])) as link:
            st = link.states[1]

            async def send(data: bytes) -> None:
                await link.send_rtcm(data)

            deadline = time.monotonic() + 10
            while st.fix_type < 0 and time.monotonic() < deadline:
                await asyncio.sleep(0.2)
            assert st.fix_type == 3 and st.h_acc > 1.0, "a receiver without corrections reports a 3-D fix"
            feed = CorrectionsFeed(parse_source(base.url), send, position=lambda: HOME[:3])
            task = asyncio.create_task(feed.run())
            try:
                seen = set()
                deadline = time.monotonic() + 25
                while time.monotonic() < deadline and st.fix_type != 6:
                    seen.add(st.fix_type)
                    await asyncio.sleep(0.2)
                assert st.fix_type == 6 and 5 in seen, (st.fix_type, seen)
                t_fix = time.monotonic()
                while time.monotonic() - t_fix < 8 and not st.h_acc < 0.1:
                    await asyncio.sleep(0.2)  # the reported accuracy converges as the EKF does
                assert st.h_acc < 0.1
                sent = feed.stats.frames
                for sysid in (1, 2):  # every vehicle gets every frame, once (GPS_RTCM_DATA reaches all links)
                    state = dict(kv.split("=") for kv in fleet.control(sysid, "state").split())
                    assert int(state["rtcm_bad"]) == 0 and sent - 10 <= int(state["rtcm_ok"]) <= sent + 1, (state, sent)
                assert link.states[2].fix_type == 6
                base.control("inject rtk-loss@0+60")
                t0 = time.monotonic()
                while time.monotonic() - t0 < 12 and st.fix_type == 6:
                    await asyncio.sleep(0.2)
                assert st.fix_type == 5, "RTK fixed outlived the corrections"
                assert 4.0 <= time.monotonic() - t0 <= 9.0
                assert feed.stats.age() > 4.0
            finally:
                task.cancel()
                try:
                    await task
                except asyncio.CancelledError:
                    pass


@pytest.mark.slow
def test_bad_rtk_input_is_one_line_and_exit_2(tmp_path, mission_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "gcs.cli", "run", str(mission_path("bridge-alignment")), "--sim"]
    for extra, text in ((["--rtk", "ntrip://nohost"], "needs a host and one mountpoint"),
                        (["--rtk", "carrier-pigeon:1"], "unknown source"),
                        (["--rtk", "serial:/dev/ttyNOSUCH0"], "serial device /dev/ttyNOSUCH0 does not exist"),
                        (["--inject", "rtk-loss@20+30"], "add --rtk-base")):
        if "nohost" in extra[1]:  # a process of its own, as a user runs it; the others in this one
            r = subprocess.run(cmd + extra + ["--log", str(tmp_path / "l")], cwd=ROOT, env=env, capture_output=True,
                               text=True, timeout=120)
        else:
            r = cli(*cmd[3:], *extra, "--log", tmp_path / "l")
        assert r.returncode == 2, (extra, r.stdout[-500:], r.stderr[-800:])
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and text in lines[0] and "Traceback" not in r.stderr, (extra, r.stderr)


def test_rtk_refusals_through_the_cli_are_one_line_exit_2_and_nothing_armed(tmp_path, bundle, base):
    """Issue 26, item 4: a caster refusing the credentials (401), one without the mountpoint,
    and nothing listening, each through ``run --sim --rtk``: exit 2, one line naming what is
    wrong, the password never printed, and no vehicle ever armed (ground truth)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    host = base.url.split("@", 1)[1].rsplit("/", 1)[0]  # 127.0.0.1:PORT
    cases = {"401": (f"ntrip://sim:s3cret-pw@{host}/SIM", "401"),
             "mountpoint": (f"ntrip://sim:sim@{host}/NOWHERE", "'NOWHERE' is not in the caster's source table"),
             "nobody": ("ntrip://sim:s3cret-pw@127.0.0.1:9/SIM", "refused")}
    procs = {}
    for name, (url, _) in cases.items():
        cmd = [sys.executable, "-m", "gcs.cli", "run", "--plan", str(bundle("bridge-alignment")), "--sim", "--quiet",
               "--ready-delay", "1", "--rtk", url, "--log", str(tmp_path / name / "log"),
               "--truth-dir", str(tmp_path / name / "truth")]
        procs[name] = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True)
    for name, p in procs.items():
        out, err = p.communicate(timeout=240)
        assert p.returncode == 2, (name, out[-500:], err[-800:])
        lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("WARNING")]
        assert len(lines) == 1 and lines[0].startswith("error: ") and cases[name][1] in lines[0], (name, err)
        assert "s3cret-pw" not in out + err and "Traceback" not in err, (name, err)
        truths = sorted((tmp_path / name / "truth").glob("truth-*.csv"))
        assert len(truths) == 3, (name, truths)
        for truth in truths:
            assert not any(float(a) for a in load_truth(truth, LocalFrame(*HOME[:3]))["armed"]), (name, truth)


@pytest.mark.slow
def test_the_issue_flights_on_ground_truth(tmp_path, mission_path, planned):
    """Three flights at once (distinct ports): standalone GPS refused at preflight (exit 5), naming
    the vehicle, its accuracy and the need; RTK through the local caster completes (exit 0) with
    every vehicle RTK fixed before take-off; corrections cut 10 s into the mission end in a hold
    of hold_s and a positioning abort (exit 4), all landed.  The true distance never falls below 2 r_Q."""
    mp = planned("bridge-alignment")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    fast = [a for p in SIM_FAST for a in ("--sim-param", p)]  # quicker climbs and landings, same mission
    # landing where the mission ends: the RTL home is not what is judged here
    mission = mission_copy(tmp_path / "M", "bridge-alignment.yaml", end_action="land")
    runs = {"standalone": ["--gnss", "standalone", "--preflight-wait", "10"],
            "rtk": ["--gnss", "rtk", "--rtk-base", *fast],
            "rtk-loss": ["--gnss", "rtk", "--rtk-base", "--inject", "rtk-loss@10+30", *fast]}
    procs = {}
    for name, extra in runs.items():
        d = tmp_path / name
        procs[name] = (d, subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "run", str(mission), "--sim", *extra,
             "--log", str(d / "log"), "--truth-dir", str(d / "truth"), "--sim-seed", str(len(procs) + 3)],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    out = {}
    for name, (d, p) in procs.items():
        out[name] = p.communicate(timeout=420)[0]
    codes = {name: p.returncode for name, (_, p) in procs.items()}
    for name, want in {"standalone": 5, "rtk": 0, "rtk-loss": 4}.items():
        # one assertion a run, so a failure shows that run's own last lines (pytest folds long ones)
        assert codes[name] == want, f"{name}: exit {codes[name]}, not {want}:\n{out[name][-1200:]}"

    refusal = out["standalone"]
    assert "positioning - measured 3-D, h_acc up to 1.20 m" in refusal and "sim-1 (sysid 1)" in refusal
    need = mp.positioning  # the alignment line, 2.4 m apart: RTK fixed
    assert need.required_fix == "rtk_fixed"
    assert f"the plan needs RTK fixed or better and h_acc <= {need.max_h_acc:.2f} m" in refusal
    s = json.loads((tmp_path / "standalone" / "log" / "summary.json").read_text())
    assert s["outcome"] == "refused"
    assert all(not (tmp_path / "standalone" / "truth" / f"truth-{i}.csv").exists()
               or max(float(r.split(",")[11]) for r in
                      (tmp_path / "standalone" / "truth" / f"truth-{i}.csv").read_text().splitlines()[1:]) == 0
               for i in (1, 2, 3)), "a vehicle armed although preflight refused"

    s = json.loads((tmp_path / "rtk" / "log" / "summary.json").read_text())
    assert s["outcome"] == "completed"
    pos = s["positioning"]
    assert pos["need"]["required_fix"] == "rtk_fixed"
    for v in pos["vehicles"].values():
        assert v["fix_types_seen"] == [6] and v["worst_h_acc_m"] <= pos["need"]["max_h_acc"]
    c = pos["corrections"]
    assert c["frames"] > 100 and c["frames_bad"] == 0 and c["station_id"] == 42 and "1074" in c["msg_types"]
    items = {(i["sysid"], i["name"]): i for i in s["preflight"]}
    assert all(items[(k, "positioning")]["ok"] and "RTK fixed" in items[(k, "positioning")]["reason"]
               for k in (1, 2, 3))

    s = json.loads((tmp_path / "rtk-loss" / "log" / "summary.json").read_text())
    assert s["outcome"] == "aborted" and s["abort_rule"] == "positioning", s["abort_reason"]
    holds = [h["event"] for h in s["positioning"]["holds"]]
    assert holds[0] == "positioning_hold"
    events = [json.loads(ln) for ln in (tmp_path / "rtk-loss" / "log" / "events.jsonl").read_text().splitlines()]
    hold = next(e for e in events if e["kind"] == "positioning_hold")
    abort = next(e for e in events if e["kind"] == "abort")
    assert "RTK corrections stale" in hold["reason"]
    hold_s = mp.mission.execution.positioning.hold_s
    # the hold lasts hold_s and the abort says it did not recover.  (The base's fault clock starts
    # with the mission's: the corrections stop 10 s in, stale 3 s later, well before the
    # alignment's t1 at 21 s: the formation holds in its nominal shape, 3.6 m apart, and RTK
    # float's 0.35 m within the hold widens the pair limit to 2.7 m at most, so the uncertainty
    # cannot cover the spacing and abort early, as it can in the shrinking line)
    assert hold_s - 0.2 <= abort["t"] - hold["t"] <= hold_s + 0.5, (abort["t"] - hold["t"], abort["reason"])
    assert "did not recover" in abort["reason"] and "uncertainty now covers" not in abort["reason"], abort["reason"]
    assert s["vehicles"] and all("landed" in r for r in s["vehicles"].values())

    for name in ("rtk", "rtk-loss"):
        truths = [load_truth(tmp_path / name / "truth" / f"truth-{i}.csv", mp.mission.frame) for i in (1, 2, 3)]
        for tr in truths:
            assert tr["landed"][-1] == 1 and tr["armed"][-1] == 0, name
        _, grid = common_grid(truths)
        assert min_separation(grid) >= 2 * mp.mission.constraints.r_q, name


async def test_tcp_stream_and_recorded_file_sources(tmp_path):
    """``tcp:HOST:PORT`` (a base station's raw stream) and ``file:PATH`` (recorded RTCM, replayed
    an epoch a second) go through the same framer; a recording with no valid frame is named."""
    from sitl.rtk_base import RtcmSource

    src = RtcmSource(HOME[0], HOME[1], HOME[2], station_id=9)
    epochs = [b"".join(src.epoch(1.0e9 + k)) for k in range(3)]
    rec = tmp_path / "day.rtcm"
    rec.write_bytes(b"".join(epochs))

    async def serve(reader, writer):
        for e in epochs:
            writer.write(e[:17])  # split mid-frame, as TCP may
            await writer.drain()
            writer.write(e[17:])
            await asyncio.sleep(0.3)
        writer.close()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    try:
        why, feed, _ = await _collect(f"tcp:127.0.0.1:{port}", 1.5)
    finally:
        server.close()
    assert why is None and feed.stats.frames >= 15 and feed.stats.station_id == 9 and feed.stats.frames_bad == 0
    assert feed.stats.reconnects >= 1 and feed.stats.last_error  # the base closed: named, and connected again
    why, feed, sent = await _collect(f"file:{rec}", 2.2)
    assert why is None and feed.stats.frames >= 10 and feed.stats.msg_types[1074] >= 2
    assert sent[0] == epochs[0][:len(sent[0])]  # an epoch at a time, in order
    (tmp_path / "junk.rtcm").write_bytes(b"not rtcm at all" * 10)
    why, _, _ = await _collect(f"file:{tmp_path / 'junk.rtcm'}", 0)
    assert "holds no valid RTCM 3 frame" in why


def test_sitl_rtk_base_prints_its_caster_and_writes_it_into_the_fleet_file(tmp_path, mission_path):
    import yaml

    from .sitl_cli import sitl_cli

    fleet_file = tmp_path / "fleet.yaml"
    with sitl_cli(mission_path("bridge-alignment"), fleet_file, "--gnss", "rtk", "--rtk-base", "--ready-delay", "1") as p:
        assert fleet_file.exists(), p.stdout.read() if p.poll() is not None else "no fleet file"
        d = yaml.safe_load(fleet_file.read_text())
        assert d["rtk"].startswith("ntrip://sim:sim@127.0.0.1:") and d["rtk"].endswith("/SIM")
        assert d["rtk_control"].startswith("127.0.0.1:")
        reply = send_control(d["rtk_control"], "stats", 2.0)
        assert "frames=" in reply
    assert f"rtk base: NTRIP caster {d['rtk']}" in p.stdout.read()


@pytest.mark.slow
def test_corrections_that_stop_before_take_off_are_refused_by_age(tmp_path, mission_path):
    """Issue 26, item 3: a base station that sends three epochs and then goes silent, its TCP
    connection still open (a radio link or a base that hung): ``run --sim --gnss rtk --rtk
    tcp:...`` refuses at preflight (exit 5) with the corrections' age against the limit, the
    receivers never reach the RTK fixed the plan needs, and nothing arms (ground truth)."""
    import socket
    import threading

    from planning.mission_files import load_mission
    from sitl.rtk_base import RtcmSource

    m = load_mission(mission_path("bridge-alignment"))
    src = RtcmSource(m.frame.lat0, m.frame.lon0, m.frame.alt0, station_id=7)
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(120.0)
    port = server.getsockname()[1]
    done = threading.Event()

    def serve() -> None:
        try:
            conn, _ = server.accept()
        except OSError:
            return
        with conn:
            for k in range(3):
                conn.sendall(b"".join(src.epoch(time.time())))
                time.sleep(1.0)
            done.wait(180.0)  # silent, the connection held open

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    log, truth = tmp_path / "log", tmp_path / "truth"
    try:
        p = subprocess.run([sys.executable, "-m", "gcs.cli", "run", str(mission_path("bridge-alignment")), "--sim",
                            "--gnss", "rtk", "--rtk", f"tcp:127.0.0.1:{port}", "--quiet", "--ready-delay", "1",
                            "--preflight-wait", "10", "--log", str(log), "--truth-dir", str(truth)],
                           cwd=ROOT, capture_output=True, text=True, timeout=240)
    finally:
        done.set()
        server.close()
    assert p.returncode == 5, p.stdout[-800:] + p.stderr[-800:]
    line = [x.strip() for x in p.stdout.splitlines() if x.strip().startswith("preflight NO: RTK corrections - ")]
    assert len(line) == 1, p.stdout
    age = float(line[0].split("last frame ")[1].split(" s ago")[0])
    assert age > m.execution.positioning.max_corrections_age, line[0]
    assert f"tcp:127.0.0.1:{port}" in line[0] and "base station 7" in line[0]
    for n in (1, 2, 3):
        assert f"preflight NO: sim-{n} (sysid {n}): positioning - " in p.stdout, p.stdout
    assert "Traceback" not in p.stdout + p.stderr
    for k in (1, 2, 3):
        assert not any(load_truth(truth / f"truth-{k}.csv", m.frame)["armed"]), f"UAV{k} armed"
