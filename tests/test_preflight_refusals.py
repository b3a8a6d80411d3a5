"""Preflight refusals the README promises, through the CLI (issue 26, item 3): exit 5, one line per
vehicle and item that names the value and what the mission needs, nothing armed (judged on the
simulated vehicles' ground truth, not on what the GCS believed)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from .gcs_helpers import mission_copy
from .load import cpu_slot
from .sitl_cli import ROOT, sitl_cli

CASES = {
    # every vehicle 30 % at take-off: the alignment mission needs its reserve plus the flight
    "battery below the mission's need": (["--battery", "30"], [
        "preflight NO: sim-1 (sysid 1): battery - 29 %, mission needs 40 %",
        "preflight NO: sim-2 (sysid 2): battery - 29 %, mission needs 40 %",
        "preflight NO: sim-3 (sysid 3): battery - 29 %, mission needs 40 %"]),
    # the staggered RTL heights are the return proof's: a vehicle that will not take its own is
    # refused (these three cases read what the mission needs from the plan flown: sim-N, slot N-1)
    "RTL_ALT write refused": (["--sim-refuse-param", "2:RTL_ALT"], lambda mp: [
        f"preflight NO: sim-2 (sysid 2): param RTL_ALT - is 1500, mission needs {mp.return_proof.heights[1] * 100:g} "
        "(the write was not taken"]),
    # ... and so is one that will not take its place in the failsafe departure order
    "FS_GCS_TIMEOUT write refused": (["--sim-refuse-param", "1:FS_GCS_TIMEOUT"], lambda mp: [
        f"preflight NO: sim-1 (sysid 1): param FS_GCS_TIMEOUT - is 5, mission needs "
        f"{mp.return_proof.fs_gcs_timeouts[0]:g} (the write was not taken"]),
    # the plan has pictures for every UAV (pier 5, light pole 4): a firmware with no camera backend
    # would accept each trigger and take nothing
    "no camera configured": (["--sim-param", "CAM1_TYPE=0"], lambda mp: [
        f"preflight NO: sim-{n} (sysid {n}): camera - CAM1_TYPE 0: no camera configured, and the plan has "
        f"{len(mp.capture.for_uav(n))} pictures for it" for n in (1, 2, 3)]),
    # a gimbal that does not go where it is asked (here its pitch range stops it at -10 deg, as
    # ArduPilot clamps a DO_MOUNT_CONTROL to MNT1_PITCH_MIN): preflight points it at -30 and reads
    # its reported pitch (GIMBAL_DEVICE_ATTITUDE_STATUS) back
    "gimbal does not point": (["--sim-param", "MNT1_PITCH_MIN=-10"], [
        f"preflight NO: sim-{n} (sysid {n}): gimbal answers - asked -30 deg, reports -10.0 deg after 4 s: it does "
        "not point where asked" for n in (1, 2, 3)]),
    # the plan's proof assumed WPNAV_ACCEL 2.5 m/s^2; vehicles that brake at 0.5 run on into each
    # other on a failsafe return: preflight proves the return again with their own and refuses it
    "return not proven with the vehicles' own braking": (["--sim-param", "WPNAV_ACCEL=50"], [
        "preflight NO: return proven - return: UAV1 & UAV2 come "]),
}


def _nothing_armed(log, truth, by_pilot: tuple[int, ...] = ()) -> None:
    """The GCS sent no arm, take-off or mode command, and (ground truth) no vehicle's motors ever
    armed but those its pilot armed (``by_pilot``)."""
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    assert not any(e["kind"] == "command" and e["command"] in ("arm", "takeoff", "land", "rtl", "hold")
                   for e in events)
    for k in sorted({1, 2, 3} - set(by_pilot)):
        with open(truth / f"truth-{k}.csv") as fh:
            rows = list(csv.DictReader(fh))
        assert rows and all(r["armed"] in ("0", "0.0", "False") for r in rows), (k, {r["armed"] for r in rows})


# a fleet as it stands: started by ``formation-gcs sitl`` (faults T from its launch), then flown
# by ``run --fleet``: (the fleet's mission, its sitl arguments, the lines preflight must print)
FLEET_CASES = {
    # the fleet stands on the rotation mission's slots, 57-58 m from the alignment's
    "off the start slots": ("missions/bridge-rotation.yaml", [], [
        "preflight NO: sim-1 (sysid 1): at its start slot - ",
        "preflight NO: sim-2 (sysid 2): at its start slot - ",
        "preflight NO: sim-3 (sysid 3): at its start slot - "]),
    # vehicle 2's GPS is out from power-on (the launcher does not wait for it): no fix, no EKF
    # position, and so never a home
    "no GPS, EKF or home": ("missions/bridge-alignment.yaml", ["--inject", "gps-loss:2@0+900"], [
        "preflight NO: sim-2 (sysid 2): GPS 3-D fix - ",
        "preflight NO: sim-2 (sysid 2): home set - no HOME_POSITION yet",
        "preflight NO: sim-2 (sysid 2): EKF / health - "]),
    # vehicle 2's pilot took it up 3 m before the GCS came: the GCS refuses it and leaves it be
    "armed and in the air": ("missions/bridge-alignment.yaml", ["--inject", "pilot-takeoff:2@4,up=3"], [
        "preflight NO: sim-2 (sysid 2): on the ground, disarmed - armed, in air: its pilot must land and disarm it"]),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(FLEET_CASES))
def test_a_fleet_not_ready_where_it_stands_is_refused_exit_5_by_vehicle(case, tmp_path, bundle):
    fleet_mission, sitl_args, lines = FLEET_CASES[case]
    log, truth, fleet_file = tmp_path / "log", tmp_path / "truth", tmp_path / "fleet.yaml"
    with sitl_cli(fleet_mission, fleet_file, "--truth-dir", str(truth), "--ready-delay", "1", *sitl_args,
                  ready_s=240.0) as sitl:
        assert fleet_file.exists(), sitl.stdout.read() if sitl.poll() is not None else "sitl still starting"
        p = subprocess.run([sys.executable, "-m", "gcs.cli", "run", "--plan", str(bundle("bridge-alignment")),
                            "--fleet", str(fleet_file), "--log", str(log), "--quiet", "--preflight-wait", "10"],
                           cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert p.returncode == 5, p.stdout + p.stderr
    for line in lines:
        assert line in p.stdout, p.stdout
    if case == "off the start slots":
        metres = [float(x.split("at its start slot - ")[1].split(" m")[0]) for x in p.stdout.splitlines()
                  if "at its start slot - " in x]
        assert len(metres) == 3 and all(50.0 < d < 65.0 for d in metres), metres
        assert "(limit " in p.stdout
    else:  # the two vehicles with GPS pass every item of their own
        assert "sim-1 (sysid 1)" not in "".join(x for x in p.stdout.splitlines() if "preflight NO" in x)
        assert "sim-3 (sysid 3)" not in "".join(x for x in p.stdout.splitlines() if "preflight NO" in x)
    assert "Traceback" not in p.stdout + p.stderr
    if case == "armed and in the air":
        _nothing_armed(log, truth, by_pilot=(2,))
        with open(truth / "truth-2.csv") as fh:
            last = [r for r in csv.DictReader(fh) if r.get("down")][-1]  # the last whole row
        assert float(last["armed"]) == 1 and -float(last["down"]) > 2.5, "the pilot's vehicle was not left in the air"
    else:
        _nothing_armed(log, truth)


@pytest.mark.parametrize("case", list(CASES))
def test_preflight_refusal_is_exit_5_one_line_each_and_nothing_armed(case, tmp_path, bundle):
    extra, lines = CASES[case]
    if callable(lines):
        from gcs.plan.plan_bundle import load_bundle

        lines = lines(load_bundle(bundle("bridge-alignment")))
        assert all(" 0 pictures" not in x for x in lines), lines  # every UAV has pictures to take
    log, truth = tmp_path / "log", tmp_path / "truth"
    with cpu_slot():  # on simulated time: preflight's judgement, not the link, is the subject
        p = subprocess.run([sys.executable, "-m", "gcs.cli", "run", "--plan", str(bundle("bridge-alignment")), "--sim",
                            "--fast", "--log", str(log), "--truth-dir", str(truth), "--ready-delay", "1", "--quiet",
                            "--preflight-wait", "10", *extra], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert p.returncode == 5, p.stdout + p.stderr
    for line in lines:
        assert line in p.stdout, p.stdout
    assert p.stdout.count("preflight NO") == len(lines), p.stdout
    assert "Traceback" not in p.stdout + p.stderr
    _nothing_armed(log, truth)


def test_an_infeasible_plan_is_refused_exit_3_before_any_vehicle_starts(tmp_path):
    """``run`` of a mission whose plan breaks a rule (a fence 6 m inside the workspace: the start
    slots are closer to its edge than FENCE_MARGIN) exits 3 with the violations named, and
    starts no simulated vehicle, connects to none and sends nothing (no truth, no log)."""
    bad = mission_copy(tmp_path / "M", "bridge-alignment.yaml", fence={"margin": 6.0})
    log, truth = tmp_path / "log", tmp_path / "truth"
    p = subprocess.run([sys.executable, "-m", "gcs.cli", "run", str(bad), "--sim", "--log", str(log), "--truth-dir",
                        str(truth), "--ready-delay", "1", "--quiet"], cwd=ROOT, capture_output=True, text=True,
                       timeout=240)
    assert p.returncode == 3, p.stdout + p.stderr
    assert "planned bridge-alignment: INFEASIBLE" in p.stdout
    err = p.stderr.splitlines()
    assert err[0] == "REFUSED: the plan breaks the mission's constraints; nothing was started or sent to a vehicle:"
    assert len(err) > 1 and all(x.startswith("  - UAV") and "FENCE_MARGIN = 6 m" in x for x in err[1:]), p.stderr
    assert "preflight" not in p.stdout and "Traceback" not in p.stderr
    assert not list(truth.glob("truth-*.csv")) and not (log / "events.jsonl").exists()
