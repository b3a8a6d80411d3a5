"""The field UI driven with Textual's Pilot against the simulated fleet (issue: TUI)."""

from __future__ import annotations

import json
import time

import pytest

from gcs.tui import make_app
from gcs.tui.app import ConfirmScreen, ErrorScreen
from gcs.tui.widgets import FleetPanel, SafetyPanel, Timeline

from .gcs_helpers import SIM_FAST, with_execution

SIZE = (160, 50)


async def until(pilot, pred, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        await pilot.pause(0.1)
    pytest.fail(f"timed out waiting for {what}")



async def connect_preflight(pilot, app) -> None:
    """Keys c then f: connected and preflight green."""
    s = app.session
    await pilot.press("c")
    await until(pilot, lambda: s.executor is not None, 60, "connection")
    await pilot.press("f")
    # preflight proves the return again at the live positions (planning.return_proof, in a thread):
    # seconds on a desk machine, 35-53 s measured on a slow shared one; the bound only ends a hang
    await until(pilot, lambda: s.executor.phase in ("ready", "refused"), 120, "preflight")
    assert s.executor.phase == "ready", [str(i) for i in s.executor.preflight_report.failures]
    # the screen redraws from the session on its own timer: the checks reach it a moment later
    await until(pilot, lambda: bool(app.last_view and app.last_view.preflight), 10, "the preflight checks on screen")


async def confirm_takeoff(pilot, app) -> None:
    """Key t, answered y: airborne and holding."""
    await pilot.press("t")
    await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), 5, "take-off confirmation")
    await pilot.press("y")
    await until(pilot, lambda: app.session.executor.phase == "airborne", 40, "take-off")


@pytest.mark.slow
async def test_tui_flies_pauses_and_aborts_from_the_keys(planned, tmp_path):
    # link_timeout 4 s, not 1.5: this test is about the keys, and CI on 5d24f42 saw the loaded
    # machine starve this process for 2.2 s (no telemetry logged from any vehicle), which aborted
    # the flight as a link loss before t1; link losses are tested on their own (test_gcs_faults).
    # tracking_abort 6 m, not 3, for the same reason: CI on 2294a4a starved the machine for 1.5 s
    # mid-leg (no telemetry logged, setpoint sends timed out), and sim-3, still flying its last
    # target, was 3.6 m from the GCS's stale setpoint when it woke: a tracking abort before t1.
    # The tracking rule is not this test's subject. Nor is separation (test_flight_rules flies it):
    # CI on e3143e4 saw the predicted separation abort the alignment between t1 and the abort key
    # ("1.19 m apart in 1.0 s", as the starved formation's clock slowed at the gate into its 1.7 m
    # line), and CI on 30fc9b4, with the prediction off, the separation rule itself ("sim-1 and
    # sim-2 are 0.88 m apart", a starved GCS's stale setpoints letting the column close up). So the
    # keys fly the rotation: 3.6 m between any two at its closest, against the alignment's 1.8 m.
    mp = with_execution(planned("bridge-rotation"), abort_action="land", link_timeout=4.0, tracking_abort=6.0,
                        prediction_horizon=0.0)
    # RTK receivers and the simulated base, as `tui --sim --gnss rtk --rtk-base`: the fleet panel's
    # fix column and the safety panel's corrections line
    app = make_app(plan=mp, sim=True, sim_params=SIM_FAST, log_dir=tmp_path / "log", preflight_wait=25,
                   positioning={"gnss": "rtk", "rtk_base": True})
    async with app.run_test(size=SIZE) as pilot:
        s = app.session
        await connect_preflight(pilot, app)
        assert app.last_view.preflight and all(c.ok for c in app.last_view.preflight), app.last_view.preflight
        # the rotation flies on float too (preflight may pass before the fix): the panel shows it come
        # to fixed (sitl.gnss: FLOAT_AFTER_S + FIX_AFTER_S of corrections)

        def fleet_text() -> str:
            return "".join(str(c) for row in app.query_one(FleetPanel).rows for c in app.query_one(FleetPanel).get_row(row))

        await until(pilot, lambda: fleet_text().count("FIXED") == 3, 30, "RTK fixed on the fleet panel")
        assert "FLOAT" not in fleet_text(), fleet_text()
        await pilot.pause(0.3)
        safety = app.query_one(SafetyPanel).render().plain
        assert "RTK ntrip://sim:***@127.0.0.1:" in safety and "base 42" in safety, safety
        assert "positioning needed: RTK float or better" in safety, safety  # the rotation's 3.61 m asks no more
        # take-off asks first; "n" leaves everything on the ground
        await pilot.press("t")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), 5, "take-off confirmation")
        await pilot.press("n")
        await pilot.pause(0.5)
        assert s.executor.phase == "ready" and not s.airborne
        await confirm_takeoff(pilot, app)
        await pilot.press("s")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), 5, "start confirmation")
        await pilot.press("y")
        await until(pilot, lambda: s.executor.phase == "mission", 30, "mission start")
        # pause / resume from the space bar
        await pilot.press("space")
        await until(pilot, lambda: s.executor.paused, 2, "pause")
        await pilot.pause(2.0)
        assert app.last_view.paused and "PAUSED" in app.query_one(Timeline).render().plain
        await pilot.press("space")
        await until(pilot, lambda: not s.executor.paused, 2, "resume")
        # the first transition appears on the timeline with its actual time
        tr = s.executor.transitions[0]
        await until(pilot, lambda: "t1" in tr.actual, 60, "the transition's t1")
        await pilot.pause(0.3)
        text = app.query_one(Timeline).render().plain
        assert f"t1 {tr.planned['t1']:.1f}/{tr.actual['t1']:.1f} s" in text
        # quit while airborne asks; the abort key works even with that question open, and never asks
        await pilot.press("q")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), 5, "quit confirmation")
        await pilot.press("a")
        await until(pilot, lambda: s.executor.outcome == "aborted", 3, "abort")
        assert "operator abort" in s.executor.abort_reason
        await pilot.press("n")
        await until(pilot, lambda: s.executor.done.is_set(), 60, "landing after the abort")
        await pilot.pause(0.3)
        assert app.last_view.abort_reason and "operator abort" in app.last_view.abort_reason
        await pilot.press("q")  # everything is down: quits without asking
        await until(pilot, lambda: not app.is_running, 15, "quit")
    events = [json.loads(x) for x in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    assert "pause" in kinds and "resume" in kinds and "abort" in kinds and "transition" in kinds


async def test_tui_quit_while_airborne_confirms_and_hands_over_to_the_failsafe(planned, tmp_path):
    mp = planned("bridge-alignment")
    app = make_app(plan=mp, sim=True, sim_params=SIM_FAST, log_dir=tmp_path / "log", preflight_wait=20)
    async with app.run_test(size=SIZE) as pilot:
        await connect_preflight(pilot, app)
        await confirm_takeoff(pilot, app)
        await pilot.press("q")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), 5, "quit confirmation")
        assert "AIRBORNE" in app.screen.question
        await pilot.press("y")
        await until(pilot, lambda: not app.is_running, 20, "quit")
    # they were left armed in the air, so `formation-gcs tui` exits 7 (gcs.exit_codes), not 0
    assert sorted(app.session.left_armed) == [1, 2, 3], app.session.left_armed
    assert all("when the operator quit" in why for why in app.session.left_armed.values())
    events = [json.loads(x) for x in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    # never left without a command, never all sent home at once: held together, then each on its
    # own proven failsafe (RTL_ALT and FS_GCS_TIMEOUT as the return proof set them)
    handover = next(e for e in events if e["kind"] == "handover")
    assert handover["held"] == [1, 2, 3]
    timeouts = sorted(v["fs_gcs_timeout_s"] for v in handover["failsafe"].values())
    assert len(set(timeouts)) == 3, "the failsafe departures must be staggered"
    holds = [e for e in events if e["kind"] == "command" and e["command"] == "hold_setpoint" and e["ok"]]
    assert sorted(e["sysid"] for e in holds) == [1, 2, 3]
    assert not any(e["kind"] == "command" and e["command"] == "rtl" for e in events)
    assert any(e["kind"] == "quit" for e in events)


async def test_tui_bad_mission_shows_an_error_screen(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nworkspace: {corners: [{lat: 0, lon: 0}, {lat: 0.001, lon: 0.001}]}\n"
                   "start: {east: 10, north: 10, up: 10}\ngoal: {east: 50, north: 50, up: 99}\nconstraints: {r_q: -1}\n")
    app = make_app(bad, sim=True)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.5)
        assert isinstance(app.screen, ErrorScreen)
        text = str(app.screen.query_one("#error-text").render())
        assert "constraints.r_q" in text and "-1" in text and "greater than 0" in text
        assert "Traceback" not in text
        await pilot.press("q")
        await until(pilot, lambda: not app.is_running, 5, "quit")


async def test_tui_shows_the_bundles_digest_and_whether_it_was_rehearsed(tmp_path):
    """``tui --plan P --rehearsals DIR``: the safety panel names the plan's digest and the
    rehearsal of that digest found under DIR (or that there is none)."""
    from pathlib import Path

    from gcs.plan.plan_bundle import load_bundle, plan_file, write_bundle
    from gcs.plan.plan_output import write_outputs

    root = Path(__file__).resolve().parents[1]
    mp = plan_file(root / "missions" / "bridge-rotation.yaml")
    bundle = tmp_path / "P"
    write_bundle(mp, bundle, write_outputs(mp, bundle, plots=False))
    rehearsals = tmp_path / "rehearsals"
    (rehearsals / "monday").mkdir(parents=True)
    flown = load_bundle(bundle)
    app = make_app(plan=flown, bundle=bundle, sim=True, rehearsals=rehearsals)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.3)
        text = app.query_one(SafetyPanel).render().plain
        assert f"plan digest {flown.provenance.short} (plan bundle {bundle})" in text
        assert "rehearsed: NOT rehearsed" in text
        (rehearsals / "monday" / "rehearsal.json").write_text(json.dumps(
            {"plan_digest": flown.provenance.digest, "totals": {"runs": 6, "completed": 5, "failures": 0}}))
        (rehearsals / "other.json").write_text("{}")
        # the bundle is checked again (planned again to check its digest, in a thread: about 30 s on a
        # slow shared machine), and the rehearsals looked up again
        await pilot.press("p")
        await until(pilot, lambda: "rehearsed: ok: 5/6 completed" in app.query_one(SafetyPanel).render().plain, 90,
                    "the rehearsal found")


async def test_the_ui_takes_a_rehearsal_runs_seed_and_faults(planned, tmp_path):
    """A rehearsal's ``replay_tui`` gives the UI the run's ``--sim-seed`` and ``--inject``: the
    session starts its simulated fleet with them and sends each fault to its vehicle's control
    socket when the mission clock starts (as ``run`` does)."""
    import asyncio

    from gcs.runs.operator_session import OperatorSession
    from gcs.sim.simulator import parse_fault

    log = tmp_path / "log"
    s = OperatorSession(None, plan=planned("bridge-rotation"), sim=True, log_dir=log, sim_params=list(SIM_FAST),
                        sim_seed=7, faults=[parse_fault("gps-loss:2@30+1")], ready_delay=1.0)
    try:
        ex = await s.connect()
        starts = [cb for cb in ex.mission_start_listeners if "schedule_faults" in cb.__qualname__]
        assert len(starts) == 1  # scheduled once, for the mission clock's start

        async def clock_starts() -> None:
            starts[0]()
            await asyncio.sleep(1.0)

        await s._on_flight(clock_starts())
    finally:
        await s.close()
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    (inj,) = [e for e in events if e["kind"] == "fault_injected"]
    assert inj["spec"] == "gps-loss:2@30+1" and inj["reply"].startswith("ok"), inj
