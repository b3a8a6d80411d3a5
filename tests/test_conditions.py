"""The day's conditions: the wind as pilots say it, the shared air's turbulence spectrum and gusts,
the battery at boot, and the same conditions as ArduPilot SITL parameters (issue 12)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import welch

from sitl.battery import Battery
from sitl.conditions import Conditions, ConditionsError
from sitl.wind import Air, Wind, WindSpecError, dryden_psd, parse_wind

from .cli_in_process import cli


def test_wind_spec_as_pilots_say_it():
    w = parse_wind("5@270,gust=8,turb=1.2")
    assert (w.speed, w.from_deg, w.gust, w.turb) == (5.0, 270.0, 8.0, 1.2)
    assert w.toward_deg == 90.0  # from the west blows toward the east
    assert parse_wind(w.to_spec()) == w
    calm = parse_wind("0")
    assert calm.speed == 0 and calm.gust is None and calm.turb_sigma == 0.0
    assert parse_wind("4").turb_sigma == pytest.approx(0.6)  # the stated default share of the mean


@pytest.mark.parametrize("bad, says", [
    ("fast", "expected SPEED"), ("5@", "expected SPEED"), ("5@400", "0 to 359"), ("30", "above 25"),
    ("5,gust=3", "at least the mean"), ("5,gusts=8", "unknown key 'gusts'"), ("5,gust=x", "not a number"),
    ("5,turb=-1", "0 or more"), ("-5", "expected SPEED"), ("5,gust=nan", "0 or more"),
])
def test_malformed_wind_is_named(bad, says):
    with pytest.raises(WindSpecError, match=says):
        parse_wind(bad)


def _series(wind: Wind, seconds: float, dt: float = 0.1, t0: float = 1.9e9) -> np.ndarray:
    return np.array([wind.at_wall(t0 + k * dt) for k in range(int(seconds / dt))])


def test_the_air_has_the_stated_mean_turbulence_and_spectrum():
    spec = parse_wind("5@270,turb=0.8")
    x = _series(Wind(spec, air_seed=7), 4 * 3600)
    assert x[:, 1].mean() == pytest.approx(5.0, abs=0.3)    # toward the east
    assert x[:, 0].mean() == pytest.approx(0.0, abs=0.3)
    assert x[:, 0].std() == pytest.approx(0.8, rel=0.15)
    assert x[:, 1].std() == pytest.approx(0.8, rel=0.15)
    f, p = welch(x[:, 0] - x[:, 0].mean(), fs=10.0, nperseg=8192)
    tau = Air(spec, 7).tau
    for band in ((0.02, 0.05), (0.1, 0.3), (0.5, 1.5)):  # the Dryden shape across two decades
        sel = (f >= band[0]) & (f <= band[1])
        ratio = p[sel].mean() / np.mean([dryden_psd(v, 0.8, tau) for v in f[sel]])
        assert 0.5 < ratio < 2.0, (band, ratio)


def test_gusts_reach_the_stated_peak_and_the_fleet_shares_its_air():
    spec = parse_wind("5@270,gust=8,turb=0")
    a, b, other = Wind(spec, air_seed=3), Wind(spec, air_seed=3), Wind(spec, air_seed=4)
    x = _series(a, 3600)
    speed = np.hypot(x[:, 0], x[:, 1])
    assert speed.min() >= 5.0 - 1e-9 and speed.max() <= 8.0 + 1e-9  # 1-cos gusts on the mean, peaks up to G
    assert speed.max() > 7.0                                      # and some come close to G
    gusting = speed > 5.05
    starts = np.count_nonzero(gusting[1:] & ~gusting[:-1])
    assert 100 < starts < 260  # Poisson, a gust every 20 s on average (180 an hour)
    assert np.array_equal(x, _series(b, 3600))           # same seed: the same air in every vehicle process
    assert not np.array_equal(x, _series(other, 3600))   # another run's seed: other gusts


def test_battery_takes_off_at_the_days_charge():
    bat = Battery(lambda: 5200.0, start_pct=60.0)
    assert bat.pct() == pytest.approx(60.0)
    bat.drain(18.0, 3600 * 5200 / 18000 / 10)  # a tenth of the capacity
    assert bat.pct() == pytest.approx(50.0, abs=0.01)


def test_conditions_as_ardupilot_parameters():
    params, notes = Conditions.parse("5@270,gust=8", "standalone").ardupilot_params()
    assert params["SIM_WIND_SPD"] == 5.0 and params["SIM_WIND_DIR"] == 270.0  # ArduPilot's DIR is "coming from"
    # full speed from 1 m up, square law below it: no wind drag on a landed airframe
    assert params["SIM_WIND_T"] == 0 and params["SIM_WIND_T_ALT"] == 1.0 and params["SIM_GPS1_ACC"] == 1.2
    assert params["SIM_WIND_TURB"] == pytest.approx(math.hypot(0.75, 1.5), abs=1e-3)
    assert "no discrete gusts" in notes[0]
    with pytest.raises(ConditionsError, match="100 % at start"):
        Conditions.parse(battery="60").ardupilot_params()
    with pytest.raises(ConditionsError, match="RTK"):
        Conditions.parse(gnss="rtk").ardupilot_params()
    with pytest.raises(ConditionsError, match="10 to 100"):
        Conditions.parse(battery="5")
    assert Conditions.parse("3@90", "dgps", "70").cli_args() == ["--wind", "3@90", "--gnss", "dgps", "--battery", "70"]
    assert Conditions().cli_args() == []


@pytest.mark.parametrize("args, says", [
    (["run", "missions/bridge-alignment.yaml", "--sim", "--wind", "5@east"], "--wind '5@east': expected SPEED"),
    (["run", "missions/bridge-alignment.yaml", "--sim", "--battery", "120"], "--battery 120: must be 10 to 100"),
    (["run", "missions/bridge-alignment.yaml", "--fleet", "f.yaml", "--wind", "5"], "need --sim"),
    (["sitl", "missions/bridge-alignment.yaml", "--wind", "5,gust=2"], "at least the mean"),
    (["tui", "missions/bridge-alignment.yaml", "--sim", "--wind", "99"], "above 25"),
    (["run", "missions/bridge-alignment.yaml", "--sim", "--gcs-dies-at", "20"], "--gcs-dies-at cuts off the GCS"),
])
def test_bad_conditions_are_one_line_exit_2(args, says):
    if args[0] == "run":
        p = cli(*args)  # refused before anything starts: in this process
    else:  # the launcher's and the UI's in a process of their own, as a user runs them
        p = subprocess.run([sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert says in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
