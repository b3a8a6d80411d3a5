"""Flights that end early, judged on the simulators' ground truth: shared by the return tests and
``benchmarks/abort_returns.py``.

* :func:`ctrl_c`: ``formation-gcs run --sim`` gets SIGINT at mission time T;
* :func:`killed`: vehicles started by ``formation-gcs sitl``, flown by ``formation-gcs run --fleet``,
  and the GCS gets SIGKILL at T (the vehicles return on their own failsafe);
* :func:`judge`: from T until all are down, the smallest true distance between two airborne
  vehicles, the smallest true clearance to an obstacle surface (the deck's included), whether all
  landed at home, how high any climbed and how far any drifted from where it was at T.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from planning.mission_files import load_mission

from .gcs_helpers import SIM_FAST
from .load import cpu_slot
from .sitl_cli import sitl_cli
from .truth import load_truth

ROOT = Path(__file__).resolve().parents[1]


def _events(log: Path) -> list[dict]:
    out = []
    f = log / "events.jsonl"
    if f.exists():
        for line in f.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                pass
    return out


def _wait_mission_time(log: Path, p: subprocess.Popen, t: float, timeout: float = 400.0) -> float | None:
    """Wall time (epoch s) at which the mission clock passes t, waiting for it; None if it never does.
    The run plans, proves the return, runs preflight, takes off and climbs first: about 40 s on an
    idle machine, four times that in a loaded CI run, hence the long timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and p.poll() is None:
        start = next((e["t"] for e in _events(log) if e["kind"] == "mission_start"), None)
        if start is not None:
            delay = start + t - time.time()
            if delay > 0:
                time.sleep(delay)
            return time.time()
        time.sleep(0.1)
    return None


def judge(truth_dir: Path, mission, since: float, n: int = 3, wait_s: float = 240.0) -> dict:
    """Ground truth from ``since`` until every vehicle is down (waiting up to wait_s for that)."""
    deadline = time.monotonic() + wait_s
    while True:
        truths = [load_truth(truth_dir / f"truth-{k}.csv", mission.frame) for k in range(1, n + 1)]
        down = all(tr["armed"][-1] == 0 and tr["landed"][-1] == 1 for tr in truths)
        if down or time.monotonic() > deadline:
            break
        time.sleep(1.0)
    return judge_truths(truths, mission, since)


def judge_truths(truths: list[dict], mission, since: float) -> dict:
    """Separation, clearance, rise and drift on ground truth (:func:`tests.truth.load_truth`'s
    dicts) from ``since`` to the end of the shortest record; ``all_down``: every vehicle's last
    row disarmed on the ground."""
    n = len(truths)
    down = all(tr["armed"][-1] == 0 and tr["landed"][-1] == 1 for tr in truths)
    t0 = since
    t1 = min(tr["t"][-1] for tr in truths)
    grid = np.arange(t0, t1, 0.05)
    pos = np.stack([np.stack([np.interp(grid, tr["t"], tr["enu"][:, k]) for k in range(3)], axis=1) for tr in truths])
    up = pos[:, :, 2] > 0.3
    sep, sep_at, sep_pair = np.inf, math.nan, None
    for a in range(n):
        for b in range(a + 1, n):
            both = up[a] & up[b]
            if both.any():
                dist = np.where(both, np.linalg.norm(pos[a] - pos[b], axis=-1), np.inf)
                g = int(np.argmin(dist))
                if dist[g] < sep:
                    sep, sep_at, sep_pair = float(dist[g]), float(grid[g] - t0), (a + 1, b + 1)
    site = mission.site()
    clear = float(np.where(up[..., None], site.surface_distance(pos), np.inf).min()) if len(site) else np.inf
    home = max(float(np.hypot(*(tr["enu"][-1, :2] - tr["enu"][0, :2]))) for tr in truths)
    rise = float((pos[:, :, 2].max(axis=1) - pos[:, 0, 2]).max())
    drift = float(np.linalg.norm(pos[:, -1, :2] - pos[:, 0, :2], axis=-1).max())
    return {"min_separation_m": sep, "min_separation_after_s": sep_at, "min_separation_pair": sep_pair,
            "min_clearance_m": clear, "all_down": down, "worst_home_m": home, "max_rise_m": rise, "max_drift_m": drift}


def _never_reached(p: subprocess.Popen, t: float) -> dict:
    """The error of a run whose mission clock never reached t, with what the run printed."""
    ended = p.poll() is not None
    if not ended:
        p.kill()
    out, _ = p.communicate(timeout=30)
    return {"error": f"mission never reached t = {t:g} s ({'the run ended' if ended else 'timed out'})",
            "exit": p.returncode, "output": out[-4000:]}


def _flown(mission_path: str, plan: Path | None) -> list[str]:
    """What ``run`` flies: the mission (planned by the run), or ``plan``, a bundle of it
    (tests/conftest.py's ``bundle``: planned once for the session)."""
    return ["--plan", str(plan)] if plan is not None else [mission_path]


def _on_simulated_time(cmd: list[str], d: Path, mission_path: str, t: float, kind: str) -> dict:
    """Fly ``cmd`` (a ``run --fast`` that ends the flight at mission time t, logging ``kind``
    there) in the suite's CPU slot and judge its truths from that event on."""
    with cpu_slot():
        done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=400)
    at = [e for e in _events(d / "log") if e["kind"] == kind]
    if not at:
        return {"error": f"mission never reached t = {t:g} s", "exit": done.returncode,
                "output": (done.stdout + done.stderr)[-4000:]}
    m = load_mission(mission_path)
    res = judge_truths(_truths(d / "truth", m), m, at[0]["t"])
    res["exit"], res["output"] = done.returncode, done.stdout + done.stderr
    return res


def ctrl_c(mission_path: str, t: float, out: Path, fast: bool, extra: tuple[str, ...] = (),
           plan: Path | None = None, simulated: bool = False) -> dict:
    """``formation-gcs run --sim`` (with ``extra`` arguments) interrupted at mission time t
    (``fast``: the quicker climbs and descents of SIM_FAST).  ``simulated``: on simulated time
    (``--fast``), the Ctrl-C pressed by ``--interrupt-at t``; else in real time, SIGINT sent
    when the mission has run t s."""
    d = out / f"ctrl-c-{t:g}"
    cmd = [sys.executable, "-m", "gcs.cli", "run", *_flown(mission_path, plan), "--sim", "--log", str(d / "log"),
           "--truth-dir", str(d / "truth"), "--ready-delay", "1", *extra]
    for prm in SIM_FAST if fast else []:
        cmd += ["--sim-param", prm]
    if simulated:
        return _on_simulated_time([*cmd, "--fast", "--interrupt-at", f"{t:g}"], d, mission_path, t, "interrupt_at")
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    since = _wait_mission_time(d / "log", p, t)
    if since is None:
        return _never_reached(p, t)
    p.send_signal(signal.SIGINT)
    try:
        out_text, _ = p.communicate(timeout=400)
    except subprocess.TimeoutExpired:
        p.kill()
        out_text = "timeout"
    res = judge(d / "truth", load_mission(mission_path), since)
    res["exit"] = p.returncode
    res["output"] = out_text
    return res


def killed(mission_path: str, t: float, out: Path, fast: bool, wait_s: float = 240.0,
           plan: Path | None = None, simulated: bool = False) -> dict:
    """The GCS killed at mission time t (``fast``: the quicker climbs and descents of SIM_FAST),
    judged on ground truth from then on.  ``simulated``: on simulated time (``run --fast
    --gcs-dies-at t``: the GCS cut off as a killed one is, the vehicles flown on to the ground in
    the same process); else ``run --fleet`` on a ``sitl`` fleet, SIGKILLed when the mission has run t s."""
    d = out / f"killed-{t:g}"
    d.mkdir(parents=True, exist_ok=True)
    if simulated:
        cmd = [sys.executable, "-m", "gcs.cli", "run", *_flown(mission_path, plan), "--sim", "--fast", "--log",
               str(d / "log"), "--truth-dir", str(d / "truth"), "--ready-delay", "1", "--gcs-dies-at", f"{t:g}"]
        for prm in SIM_FAST if fast else []:
            cmd += ["--sim-param", prm]
        return _on_simulated_time(cmd, d, mission_path, t, "gcs_dies_at")
    fleet_file = d / "fleet.yaml"
    args = ["--truth-dir", str(d / "truth"), "--ready-delay", "1"]
    for prm in SIM_FAST if fast else []:
        args += ["--sim-param", prm]
    with sitl_cli(mission_path, fleet_file, *args) as sitl:
        if not fleet_file.exists():
            return {"error": "the sitl fleet never became ready",
                    "output": sitl.stdout.read() if sitl.poll() is not None else "(still starting)"}
        run = subprocess.Popen([sys.executable, "-m", "gcs.cli", "run", *_flown(mission_path, plan), "--fleet",
                                str(fleet_file), "--log", str(d / "log")], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        since = _wait_mission_time(d / "log", run, t)
        if since is None:
            return _never_reached(run, t)
        run.kill()  # SIGKILL: no abort, no RTL command, nothing more from the GCS
        run.wait(10)
        return judge(d / "truth", load_mission(mission_path), since, wait_s=wait_s)




def _truths(truth_dir: Path, mission, n: int = 3) -> list[dict]:
    """Every vehicle's truth so far (a line being written as it is read is retried)."""
    for _ in range(20):
        try:
            return [load_truth(truth_dir / f"truth-{k}.csv", mission.frame) for k in range(1, n + 1)]
        except (ValueError, KeyError, TypeError, FileNotFoundError):  # TypeError: a short last line's None fields
            time.sleep(0.2)
    return [load_truth(truth_dir / f"truth-{k}.csv", mission.frame) for k in range(1, n + 1)]


def _kill_in_brake_window(run: subprocess.Popen, log: Path, into_window_s: float, wait_s: float = 400.0):
    """SIGKILL the GCS ``into_window_s`` into the first brake window its preflight named (its
    ``brake_hover`` events): (failure dict or None, those events, the window, epoch s of the kill)."""
    deadline = time.monotonic() + wait_s
    said: list[dict] = []
    while not said and time.monotonic() < deadline and run.poll() is None:
        said = [e for e in _events(log) if e["kind"] == "brake_hover"]
        time.sleep(0.2)
    if not said:
        return _never_reached(run, math.nan), said, None, math.nan
    window = said[0]["windows_s"][0]
    since = _wait_mission_time(log, run, window[0] + into_window_s)
    if since is None:
        return _never_reached(run, window[0] + into_window_s), said, window, math.nan
    run.kill()  # SIGKILL: no abort, no command, nothing more from the GCS
    run.wait(10)
    return None, said, window, since


PILOT_LANDS = "mode-change:{sysid}@0,mode=LAND"  # the pilot switches the vehicle to LAND
BATTERY_RUNS_LOW = "low-battery:{sysid}@0,pct=24"  # below the simulated low-battery level (25 %)


def _braked_at(tr: dict, since: float) -> float:
    """When (epoch s) a vehicle first flew BRAKE from ``since`` on (nan: never)."""
    m = (tr["t"] >= since) & (tr["mode"] == "BRAKE")
    return float(tr["t"][m][0]) if m.any() else math.nan


def _hover_figures(truths: list[dict], since: float, t_pilot: float) -> dict:
    """A hover under the deck from the truths (epoch s: ``since`` the GCS died, ``t_pilot`` the
    pilots acted): seconds from the death to each vehicle's BRAKE, its horizontal drift while
    braking (m), the modes it flew before its pilot acted and after, how it ended (armed, landed)
    and how far it came down from where it was when its pilot acted (m)."""
    braked = [_braked_at(tr, since) for tr in truths]
    drift, modes = [], []
    for tr, b in zip(truths, braked):
        m = (tr["t"] >= b) & (tr["t"] <= t_pilot)
        p = tr["enu"][m][:, :2] if m.any() else np.zeros((1, 2))
        drift.append(float(np.linalg.norm(p - p[0], axis=1).max()))
        modes.append(sorted(set(tr["mode"][(tr["t"] >= since) & (tr["t"] <= t_pilot)])))
    return dict(braked_after_s=[b - since for b in braked], hover_drift_m=drift, modes_before_pilot=modes,
                final_armed=[int(tr["armed"][-1]) for tr in truths], final_landed=[int(tr["landed"][-1]) for tr in truths],
                modes_after_pilot=[sorted(set(tr["mode"][tr["t"] > t_pilot])) for tr in truths],
                landing_drift_m=[_landing_drift(tr, t_pilot) for tr in truths],
                hover_s=[t_pilot - b for b in braked])


def killed_under_the_deck_fast(mission_path: str, out: Path, *, kill_at_s: float, pilot_at_s: float,
                               ends: dict[int, str] | None = None, sim_params: tuple[str, ...] = (),
                               plan: Path | None = None) -> dict:
    """The GCS dead inside a brake window, on simulated time: ``run --fast --gcs-dies-at
    kill_at_s`` (mission clock s); every vehicle should brake and hover under the deck on its own
    GCS failsafe (FS_GCS_ENABLE 7), and at mission time ``pilot_at_s`` each one's hover ends as
    ``ends`` says (sysid -> a fault: :data:`PILOT_LANDS`, the default, or
    :data:`BATTERY_RUNS_LOW`), injected with the flight's faults (a vehicle's fault runs on its
    own time, the GCS dead or not); ``sim_params``: more ``--sim-param`` values.  Judged on ground
    truth from the death (:func:`judge_truths`), plus :func:`_hover_figures`, the first brake
    window preflight named (``window_s``) and the preflight's words."""
    d = out / "under-the-deck-fast"
    log = d / "log"
    ends = ends or {}
    cmd = [sys.executable, "-m", "gcs.cli", "run", *_flown(mission_path, plan), "--sim", "--fast", "--log", str(log),
           "--truth-dir", str(d / "truth"), "--ready-delay", "1", "--gcs-dies-at", f"{kill_at_s:g}", "--quiet"]
    for prm in (*SIM_FAST, *sim_params):
        cmd += ["--sim-param", prm]
    for sysid in (1, 2, 3):
        spec = ends.get(sysid, PILOT_LANDS).format(sysid=sysid)
        kind, at = spec.split("@", 1)
        cmd += ["--inject", f"{kind}@{pilot_at_s:g}{at[1:]}"]  # the spec's @0 becomes @pilot_at_s
    res = _on_simulated_time(cmd, d, mission_path, kill_at_s, "gcs_dies_at")
    if "error" in res:
        return res
    events = _events(log)
    died = next(e for e in events if e["kind"] == "gcs_dies_at")  # there: _on_simulated_time found it
    start = next(e for e in events if e["kind"] == "mission_start")  # before it
    said = [e for e in events if e["kind"] == "brake_hover"]
    if not said:
        return {**res, "error": "preflight named no brake window"}
    truths = _truths(d / "truth", load_mission(mission_path))
    t_pilot = start["t"] - start["clock"] + pilot_at_s
    res.update(_hover_figures(truths, died["t"], t_pilot), window_s=said[0]["windows_s"][0],
               killed_at_clock_s=died["clock"], said=said, preflight=[e for e in events if e["kind"] == "preflight_item"])
    return res


def _landing_drift(tr: dict, t_from: float) -> float:
    """Horizontal distance (m) from where the vehicle was at ``t_from`` to where it came down."""
    m = tr["t"] >= t_from
    if not m.any():
        return math.nan
    p = tr["enu"][m][:, :2]
    return float(np.linalg.norm(p[-1] - p[0]))


def killed_under_the_deck_on_sitl(mission_path: str, out: Path, binary: str, *, into_window_s: float = 2.0,
                                  hover_s: float = 10.0, battery_sysid: int | None = 3) -> dict:
    """The GCS dead under the deck (:func:`killed_under_the_deck_fast`) on three real ArduCopter
    SITL instances: the GCS SIGKILLed
    ``into_window_s`` into the first brake window; its UDP ports then taken by the pilots' side
    (:class:`tests.sitl_pilot.SitlPilot`: SIM_STATE truth, mode switches).  ``hover_s`` after the
    last one braked, every pilot switches to LAND, except that vehicle ``battery_sysid``'s hover is
    ended by its own battery failsafe: BATT_FS_LOW_ACT 1 and its simulated battery dropped under
    BATT_LOW_VOLT (the firmware's low-voltage failsafe fires after BATT_LOW_TIMER)."""
    import yaml

    from .sitl_pilot import SitlPilot

    d = out / "under-the-deck-sitl"
    d.mkdir(parents=True, exist_ok=True)
    fleet_file, log = d / "fleet.yaml", d / "log"
    mission = load_mission(mission_path)
    with sitl_cli(mission_path, fleet_file, "--ardupilot", binary):
        if not fleet_file.exists():
            return {"error": "the SITL fleet never became ready"}
        vehicles = yaml.safe_load(fleet_file.read_text())["vehicles"]
        run = subprocess.Popen([sys.executable, "-m", "gcs.cli", "run", mission_path, "--fleet", str(fleet_file),
                                "--log", str(log), "--preflight-wait", "120"], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        failed, said, window, since = _kill_in_brake_window(run, log, into_window_s)
        if failed:
            return failed
        events = _events(log)
        pilot = SitlPilot({v["sysid"]: int(v["url"].rsplit(":", 1)[1]) for v in vehicles}, mission.frame)
        try:
            if not pilot.wait_heard(10.0):
                return {"error": f"the pilots' side heard {sorted(pilot.addr)} of {[v['sysid'] for v in vehicles]}"}
            pilot.request_truth()
            wait_until = time.monotonic() + 60
            while time.monotonic() < wait_until and not all(m == "BRAKE" for m in pilot.mode.values()):
                time.sleep(0.5)
            braked_at = {s: pilot.first(s, "BRAKE") - since for s in pilot.mode if pilot.first(s, "BRAKE")}
            first_heard = {s: pilot.modes_seen[s][0] for s in pilot.modes_seen if pilot.modes_seen[s]}
            time.sleep(hover_s)
            t_pilot = time.time()
            for v in vehicles:
                s = v["sysid"]
                if s == battery_sysid:
                    for name, value in (("BATT_FS_LOW_ACT", 1), ("BATT_LOW_VOLT", 11.0), ("SIM_BATT_VOLTAGE", 10.8)):
                        pilot.set_param(s, name, value)
                else:
                    pilot.set_mode(s, "LAND")
            wait_down = time.monotonic() + 120
            while time.monotonic() < wait_down:
                truths = pilot.truths()
                if all(tr["landed"][-1] == 1 for tr in truths):
                    break
                time.sleep(1.0)
            truths = pilot.truths()
        finally:
            pilot.close()
    for k, tr in enumerate(truths, start=1):  # kept beside the GCS's log, as the simulated fleet's truth is
        np.savetxt(d / f"truth-{k}.csv", np.column_stack([tr["t"], tr["enu"], tr["armed"]]), delimiter=",",
                   header="t,east,north,up,armed", comments="", fmt="%.3f")
    res = judge_truths(truths, mission, since)
    hover = [(tr["t"] <= t_pilot) & (tr["mode"] == "BRAKE") for tr in truths]
    res.update(window_s=window, said=said, preflight=[e for e in events if e["kind"] == "preflight_item"],
               braked_after_s=[braked_at.get(v["sysid"], math.nan) for v in vehicles],
               hover_drift_m=[float(np.linalg.norm(tr["enu"][h][:, :2] - tr["enu"][h][0, :2], axis=1).max())
                              if h.any() else math.nan for tr, h in zip(truths, hover)],
               modes_before_pilot=[sorted(set(tr["mode"][tr["t"] <= t_pilot])) for tr in truths],
               modes_after_pilot=[sorted(set(tr["mode"][tr["t"] > t_pilot])) for tr in truths],
               landing_drift_m=[_landing_drift(tr, t_pilot) for tr in truths],
               final_armed=[int(tr["armed"][-1]) for tr in truths], final_landed=[int(tr["landed"][-1]) for tr in truths],
               truth_rows=[int(tr["t"].size) for tr in truths],
               first_heard=[(first_heard[v["sysid"]][0] - since, first_heard[v["sysid"]][1]) if v["sysid"] in first_heard
                            else None for v in vehicles])
    return res
