"""Snapshots of the main screen at 160x50 in three states (issue: TUI).

The panels render a frozen :class:`ViewModel` (every UAV exactly on its plan), so the pictures
are deterministic; the live behaviour is tested with the simulated fleet in test_tui.py.
Update after an intended change with ``pytest tests/test_tui_snapshots.py --snapshot-update``.
"""

from __future__ import annotations

import time

import pytest

from gcs.tui import make_app, plan_view

SIZE = (160, 50)
T0 = 1_797_000_000.0  # a fixed time for the event log


@pytest.fixture(autouse=True)
def utc(monkeypatch):
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()
    yield
    monkeypatch.delenv("TZ", raising=False)
    time.tzset()


def _events(app, items):
    async def run_before(pilot):
        for i, (kind, rec) in enumerate(items):
            app.on_flight_event(kind, {"t": T0 + i * 0.5, **rec})
        await pilot.pause()
    return run_before


def test_snapshot_before_connection(snap_compare, planned):
    mp = planned("bridge-rotation")
    app = make_app(plan=mp, sim=True, frozen_view=plan_view(mp.mission.name, mp, None))
    assert snap_compare(app, terminal_size=SIZE, run_before=_events(app, [("ui", {"msg": "plan feasible"})]))


def test_snapshot_mid_mission(snap_compare, planned):
    mp = planned("bridge-rotation")
    t = (mp.trajectories.transitions[0].t2 + mp.trajectories.transitions[0].t3) / 2  # holding the rotated shape
    app = make_app(plan=mp, sim=True, frozen_view=plan_view(mp.mission.name, mp, t))
    items = [("mission_start", {"clock": 0.0}), ("transition", {"shape": "rotation", "point": "t1", "planned": 20.0}),
             ("transition", {"shape": "rotation", "point": "t2", "planned": 25.7})]
    assert snap_compare(app, terminal_size=SIZE, run_before=_events(app, items))


def test_snapshot_after_abort(snap_compare, planned):
    mp = planned("bridge-rotation")
    reason = "sim-2 (sysid 2): no telemetry for 1.5 s (limit 1.5 s): link lost"
    app = make_app(plan=mp, sim=True, frozen_view=plan_view(mp.mission.name, mp, 12.0, abort_reason=reason,
                                                            phase="returning"))
    items = [("safety", {"rule": "link_lost", "message": reason}),
             ("abort", {"reason": reason, "latency_ms": 4.8}), ("phase", {"phase": "returning"})]
    assert snap_compare(app, terminal_size=SIZE, run_before=_events(app, items))
