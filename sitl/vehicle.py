"""A simulated ArduCopter quadcopter speaking MAVLink 2 over UDP (one process per vehicle).

Faithful enough that the unchanged GCS (mavsdk 4.x) flies it as it would fly ArduCopter SITL:
identity, modes and parameters as ArduCopter's; no telemetry until streams are requested;
GUIDED position/velocity targets with ArduCopter's type masks, ignored outside GUIDED; BRAKE,
LOITER, RTL, LAND; GCS failsafe counting only heartbeats from the configured GCS system id;
GUID_TIMEOUT; battery drain; seeded wind and gusts; a GNSS receiver of a chosen class that takes
RTCM corrections; scheduled and on-demand faults.

This module holds the vehicle's state, its faults and its main loop; each concern has a module:
:mod:`.protocol` (what it does with MAVLink it receives), :mod:`.telemetry` (what it sends),
:mod:`.flight_control` (modes, position controller, physics), :mod:`.failsafes`, :mod:`.fence`
(AC_Fence: a part that decides from position, parameters and time), :mod:`.gnss`
(the receiver), :mod:`.wind`, :mod:`.battery`, :mod:`.link` (the radio and its faults),
:mod:`.truth_log`, :mod:`.params`, :mod:`.modes`, :mod:`.geodesy`.

Frames: the vehicle's local frame is NED about its home (its EKF origin), as ArduPilot's, with
ArduPilot's flat-earth latitude/longitude scaling.  Units: metres, m/s, seconds.

Run: ``python -m sitl.vehicle --sysid 1 --home LAT,LON,ALT,HDG --gcs-port 14551 ...``
"""

from __future__ import annotations

import argparse
import math
import os
import random
import select
import sys
import time
from pathlib import Path
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from .battery import Battery  # noqa: E402
from .camera import CameraGimbal  # noqa: E402
from .dataflash import LogStore, gps_week_ms  # noqa: E402
from .failsafes import Failsafes  # noqa: E402
from .fence import FenceProtocol  # noqa: E402
from .faults import Fault, FaultSpecError, parse_fault  # noqa: E402
from .flight_control import FlightControl  # noqa: E402
from .geodesy import LATLON_TO_M, Home, ne_to_geo  # noqa: E402,F401  (LATLON_TO_M: tests compare frames)
from .gnss import GNSS_CLASSES, GnssReceiver, RtcmReassembly  # noqa: E402
from .link import Link  # noqa: E402
from .modes import GUIDED, LOITER, MODE_BY_NAME, MODE_NAMES, STABILIZE  # noqa: E402
from .params import default_params  # noqa: E402
from .protocol import MavlinkProtocol  # noqa: E402
from .signing import Signing  # noqa: E402
from .telemetry import Telemetry  # noqa: E402
from .truth_log import TruthLog  # noqa: E402
from .wind import CALM, Wind, WindSpec, WindSpecError, parse_wind  # noqa: E402
from wire.reframe import MAGIC_V2, Framer, new_parser  # noqa: E402


class _Writer:
    """File-like sink pymavlink writes packed messages into; the link applies its faults.  On a
    MAVLink 1 link (``vehicle.wire_v1``) each frame goes out as MAVLink 1, extension fields left
    out, as a MAVLink 1 autopilot sends it."""

    def __init__(self, link: Link, vehicle: "SimVehicle"):
        self.link = link
        self.vehicle = vehicle
        self._parser = new_parser()
        self._framer = Framer()

    def write(self, buf: bytes) -> None:
        if self.vehicle.wire_v1:
            out = []
            for m in self._parser.parse_buffer(bytes(buf)) or []:
                frame = self._framer.v1(m, m.get_srcSystem(), drop_extensions=True)
                if isinstance(frame, bytes):  # a message MAVLink 1 lacks is not sent at all
                    out.append(frame)
            buf = b"".join(out)
            if not buf:
                return
        self.link.send(bytes(buf))


class SimVehicle(MavlinkProtocol, Telemetry, FlightControl, CameraGimbal, Failsafes, FenceProtocol, Signing):
    """One simulated ArduCopter.  Call :meth:`step` at the physics rate; it does I/O too."""

    def __init__(self, *, sysid: int, home: Home, gcs_addr: tuple[str, int], firmware: str = "4x",
                 gcs_sysid: int = 255, ready_delay: float = 2.0, seed: int = 0, wind: WindSpec = CALM,
                 air_seed: int = 0, battery_pct: float = 100.0, gnss: str = "ideal", sky_seed: int = 0, control_port: int | None = None,
                 truth_log: str | None = None, faults: list[Fault] | None = None, speedup: float = 1.0,
                 log_dir: str | None = None, refuse_params: tuple[str, ...] = (), mavlink_version: int | None = None,
                 vehicle: int | None = None, clock: Callable[[], float] | None = None,
                 epoch: Callable[[], float] | None = None, link: Link | None = None):
        # ``clock`` (monotonic s) and ``epoch`` (Unix s): the time it runs on, the machine's unless
        # given (a vehicle stepped in the GCS's process on simulated time); ``link``: its radio,
        # a UDP socket to ``gcs_addr`` unless given (sitl.link.MemoryLink: in the process)
        self._clock_fn, self._epoch_fn = clock, epoch
        self.sysid, self.home, self.firmware = sysid, home, firmware
        self.vehicle = sysid if vehicle is None else vehicle  # its number in the fleet (messages, faults)
        # the MAVLink version it sends: a Solo's link is MAVLink 1 (its controller and gimbal read
        # nothing else); like the Solo's ArduCopter 3.x it answers in MAVLink 2 once it hears
        # MAVLink 2, which is how a GCS that leaks MAVLink 2 to a Solo confuses its controller
        self.wire_v1 = (mavlink_version or (1 if firmware == "solo" else 2)) == 1
        self.v2_heard = 0  # MAVLink 2 frames received while speaking MAVLink 1 (then: switched)
        self.refused_params = set(refuse_params)  # writes the firmware denies ("Param write denied")
        self.rng = random.Random(seed)
        self.seed = seed
        # the air's and the sky's time: wall time until the vehicle first arms, then the time since
        # (:meth:`air_time`), so that a seed's gusts, turbulence and GNSS error meet the flight at
        # the same moments in every run of it, fast or real time, whenever it was launched
        self.air_anchor: float | None = None
        self.params = default_params(firmware, sysid, gcs_sysid)
        self.ready_delay = ready_delay
        self.wind_spec, self.air_seed = wind, air_seed  # the day's wind; the fleet's shared air
        self.battery_start_pct = battery_pct
        self.wind_now = (0.0, 0.0)
        self.gnss_class, self.sky_seed = gnss, sky_seed
        self.speedup = speedup
        self.link = link if link is not None else Link(gcs_addr, self.rng, self.now, control_port)
        self.link.now = self.now
        self.mav = mavlink.MAVLink(_Writer(self.link, self), srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.in_mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.in_mav.robust_parsing = True
        self.truth = TruthLog(truth_log) if truth_log else None
        self.log_store = LogStore(Path(log_dir)) if log_dir else None  # its DataFlash logs, one a boot
        self.onboard = None
        self.pending_faults = sorted(faults or [], key=lambda f: f.at_s)
        self.t0 = self.clock()
        self._reset_state()

    # ---------------------------------------------------------------- time and state
    def clock(self) -> float:
        """Monotonic seconds of the vehicle's time: the given clock, or the machine's x ``speedup``."""
        return self._clock_fn() if self._clock_fn is not None else time.monotonic() * self.speedup

    def epoch(self) -> float:
        """Unix time (s) on the vehicle's time: the given epoch, or the machine's."""
        return self._epoch_fn() if self._epoch_fn is not None else time.time()

    @property
    def land_complete(self) -> bool:
        """ArduCopter's ``ap.land_complete``: on the ground and its land detector agrees (the
        ``land-unsettled`` fault keeps it from agreeing)."""
        return self.landed and self.land_detector != "land-unsettled"

    def air_time(self) -> float:
        """Unix s until the first arming, then s since it: the time the fleet's shared air
        (:class:`sitl.wind.Wind`) and sky (:class:`sitl.gnss.SkyError`) are functions of."""
        return self.epoch() - (self.air_anchor or 0.0)

    def start_air(self) -> None:
        """At the first arming: the air's and sky's time starts at 0, the receiver's own error
        starts afresh from the vehicle's seed and the telemetry streams from their beat, so that
        what the flight meets depends on the seed and the time since arming, not on when the run
        began or how long its preflight took.
        Every vehicle of a fleet arms within a few milliseconds of the others (one command to
        all), so they keep sharing their air."""
        if self.air_anchor is None:
            self.air_anchor = self.epoch()
            self.gnss.restart_own_error(random.Random(f"own-{self.seed}"))
            # its telemetry streams and heartbeat start their beat again from now: which report a
            # GCS hears first after a fault (a GPS report or the mode change) is then the same in
            # every run of the seed, not a race decided by when the streams were asked for
            now = self.now()
            self.last_hb = now
            for mid in self.next_send:
                self.next_send[mid] = now

    def now(self) -> float:
        """Seconds since this process booted the simulated firmware."""
        return self.clock() - self.t0

    def _reset_state(self) -> None:
        self.boot = self.clock()
        self.pos = [0.0, 0.0, 0.0]       # NED about home, m (truth)
        self.vel = [0.0, 0.0, 0.0]
        self.acc_cmd = [0.0, 0.0, 0.0]   # lagged commanded acceleration
        self.vel_int = [0.0, 0.0, 0.0]   # velocity-controller integrator
        self.yaw = self.yaw_ref = math.radians(self.home.heading)  # rad; yaw_ref: the slewed yaw target
        self.gimbal_pitch = self.gimbal_target = 0.0  # deg (sitl.camera)
        self.images = 0
        self.mode = STABILIZE
        self.armed = False
        self.landed = True
        self.crashed = False
        self.motor_failed = False
        self.takeoff_alt: float | None = None
        self.target_pos: list[float] | None = None
        self.target_vel = [0.0, 0.0, 0.0]
        self.target_kind = None
        self.brake_accel = 0.0  # m/s^2: the braking built up so far in LOITER/BRAKE (sitl.flight_control)
        self.target_time = 0.0
        self.target_yaw: float | None = None  # rad: the heading GUIDED was asked for (None: keep it)
        self.rtl_stage = None
        self._rtl_alt: float | None = None
        self.land_touch_time = None
        self.armed_idle_since = None
        self.land_detector = "normal"    # or the faults "land-unsettled", "no-auto-disarm"
        self.intervals: dict[int, float] = {}   # msg id -> interval s (streams off until asked)
        self.next_send: dict[int, float] = {}
        self.last_hb = -1.0
        self.last_gcs_hb: float | None = None
        self.gcs_failsafe = False
        self.ekf_failsafe = False
        self.battery = Battery(lambda: self.param("BATT_CAPACITY"), self.battery_start_pct)
        self.batt_warned = set()
        self.link.reset()
        self.gps_lost_until = 0.0
        self.wind = Wind(self.wind_spec, self.air_seed, wall=self.air_time)
        if not hasattr(self, "gnss"):  # a reboot keeps the receiver (and its corrections state)
            self.gnss = GnssReceiver(self.gnss_class, self.rng, self.sky_seed, wall=self.air_time)
            self.rtcm_in = RtcmReassembly()
        self.ready_announced = False
        self.detached_at: float | None = None  # set by the control command ``detach``
        self._ref: dict | None = None  # shaped horizontal reference (p, v, a) the position controller tracks
        self.flyaway: tuple[float, float, float] | None = None  # (vn, ve, vd) m/s of a wrong setpoint it follows
        self.flyaway_until = math.inf    # when that setpoint stops (the rogue-setpoint fault's end)
        self.flyaway_takes_modes = False  # a rogue setpoint still lets GCS mode commands through; a flyaway not
        self._fence_reset()

    def param(self, name: str) -> float:
        return self.params[name][0]

    @property
    def ready(self) -> bool:
        """GPS 3-D fix, EKF using GPS, home set (after the boot delay, and no GPS loss)."""
        return self.now() - (self.boot - self.t0) >= self.ready_delay and not self.gps_lost

    @property
    def gps_lost(self) -> bool:
        return self.now() < self.gps_lost_until

    def statustext(self, text: str, severity: int = 6) -> None:
        self.mav.statustext_send(severity, text.encode()[:50])
        if self.onboard is not None:
            self.onboard.write("MSG", self._time_us(), text)

    def _time_us(self) -> int:
        return int((self.clock() - self.boot) * 1e6)

    def _log_onboard(self, now: float) -> None:
        """The on-board DataFlash log: parameters at boot; then at 10 Hz (with the truth log's
        cadence) what the receiver reported and the estimated position, the battery at 1 Hz,
        and every mode change and arming."""
        if self.log_store is None:
            return
        if self.onboard is None:
            self.onboard = self.log_store.new_log()
            self._logged = {"mode": None, "armed": None, "bat": -1.0, "pos": -1.0}
            for name in sorted(self.params):
                self.onboard.write("PARM", self._time_us(), name, float(self.params[name][0]))
        log, us, done = self.onboard, self._time_us(), self._logged
        if self.mode != done["mode"]:
            log.write("MODE", us, self.mode, self.mode, 1)
            done["mode"] = self.mode
        if self.armed != done["armed"]:
            log.write("ARM", us, int(self.armed), 0)
            done["armed"] = self.armed
        if now - done["pos"] >= 0.1:
            done["pos"] = now
            est, _ = self.estimate()
            lat, lon = ne_to_geo(self.home, est[0], est[1])
            g = self.gnss
            wk, ms = gps_week_ms(self.epoch())
            alt = self.home.alt - est[2]
            log.write("GPS", us, g.fix_type if self.ready and not self.gps_lost else 0, ms, wk, 14,
                      int(round(lat * 1e7)), int(round(lon * 1e7)), alt, g.h_acc)
            log.write("POS", us, int(round(lat * 1e7)), int(round(lon * 1e7)), alt, -est[2])
        if now - done["bat"] >= 1.0:
            done["bat"] = now
            log.write("BAT", us, self.battery.voltage(), self.battery.current_a, int(self.battery.pct()))

    def estimate(self) -> tuple[list[float], list[float]]:
        """What the EKF believes: truth plus the GNSS receiver's error (m, m/s, NED)."""
        err = self.gnss.error()
        return [self.pos[i] + err[i] for i in range(3)], list(self.vel)

    # ---------------------------------------------------------------- I/O
    def _receive(self) -> None:
        for data in self.link.received():
            if self.wire_v1 and data[:1] == bytes([MAGIC_V2]):
                self.v2_heard += 1
                self.wire_v1 = False
                print(f"[sim {self.vehicle}] MAVLink 2 heard on a MAVLink 1 link: answering in MAVLink 2 from now on",
                      file=sys.stderr, flush=True)
            try:
                msgs = self.in_mav.parse_buffer(data) or []
            except mavlink.MAVError:
                continue
            for m in msgs:
                try:
                    self._handle(m)
                except Exception as exc:  # a bad message must not bring the vehicle down
                    print(f"[sim {self.sysid}] error handling {m.get_type()}: {exc!r}", file=sys.stderr, flush=True)
        self.link.serve_control(self._control)

    def _control(self, line: str) -> str:
        """Control socket: ``inject SPEC`` (T relative to now), ``state``, ``stats``, ``ping`` or
        ``detach`` (outlive the launcher until landed and disarmed, as a real aircraft would)."""
        if line == "ping":
            return "pong"
        if line == "detach":
            if self.detached_at is None:
                self.detached_at = self.now()
                _quiet_stdio()  # the launcher that reads our output is about to go
            return f"ok detached armed={int(self.armed)}"
        if line == "stats":
            wall = time.monotonic() - self._run_started if getattr(self, "_run_started", None) else 0.0
            return f"steps={self._steps} sim_s={self._sim_s:.3f} wall_s={wall:.3f}"
        if line == "state":
            g = self.gnss
            return (f"mode={MODE_NAMES.get(self.mode, self.mode)} armed={int(self.armed)} landed={int(self.landed)} "
                    f"n={self.pos[0]:.3f} e={self.pos[1]:.3f} d={self.pos[2]:.3f} fix={g.fix_type} "
                    f"h_acc={g.h_acc:.3f} rtcm_ok={g.frames_ok} rtcm_bad={g.frames_bad} "
                    f"signing={int(self.signing_key is not None)} sig_rejected={self.in_mav.signing.reject_count}")
        if line.startswith("inject "):
            try:
                f = parse_fault(line[7:])
            except FaultSpecError as exc:
                return f"error {exc}"
            self.inject(f)
            return f"ok {f.to_spec()}"
        return f"error unknown control command {line!r}"

    # ---------------------------------------------------------------- faults
    def inject(self, f: Fault) -> None:
        """Schedule fault ``f`` at its T counted from now (the control socket's ``inject``)."""
        self.pending_faults.append(Fault(f.kind, f.sysid, self.now() + f.at_s, f.duration_s, f.params))
        self.pending_faults.sort(key=lambda x: x.at_s)

    def _apply_due_faults(self) -> None:
        now = self.now()
        while self.pending_faults and self.pending_faults[0].at_s <= now:
            f = self.pending_faults.pop(0)
            self.apply_fault(f)

    def apply_fault(self, f: Fault) -> None:
        now = self.now()
        until = now + (f.duration_s or 0.0)
        k = f.kind
        if k == "link-drop":
            self.link.drop(until)
        elif k == "packet-loss":
            self.link.lose(float(f.params["pct"]), until)
        elif k == "latency":
            self.link.delay(float(f.params["ms"]) / 1000.0, until)
        elif k == "gps-loss":
            self.gps_lost_until = until
            self.statustext("GPS 1: lost fix", 2)
        elif k == "mode-change":
            self._set_mode(MODE_BY_NAME.get(str(f.params["mode"]).upper(), LOITER))
        elif k == "low-battery":
            self.battery.override_pct = float(f.params["pct"])
        elif k in ("land-unsettled", "no-auto-disarm"):
            self.land_detector = k
        elif k == "motor-failure":
            self.motor_failed = True
            self.statustext("Motor 1 failure", 1)
        elif k == "gust":
            self.wind.add_gust(float(f.params["mps"]), float(f.params["dir"]), until)
        elif k == "flyaway":
            # it flies a wrong velocity setpoint (as from a faulty GCS) and takes no GCS command or
            # setpoint any more; only its own failsafes (the fence) end it
            d = math.radians(float(f.params["dir"]))
            self.flyaway = (float(f.params["mps"]) * math.cos(d), float(f.params["mps"]) * math.sin(d), 0.0)
            self.flyaway_until, self.flyaway_takes_modes = math.inf, False
        elif k == "pilot-takeoff":
            # its pilot (or another GCS on its link) arms it and takes it up before the mission
            self._set_mode(GUIDED)
            if self._arm(force=False) == mavlink.MAV_RESULT_ACCEPTED:
                self._take_off(float(f.params["up"]))
        elif k == "rogue-setpoint":
            # another client's velocity setpoint stream wins over the GCS's for the duration
            d, v = math.radians(float(f.params["dir"])), float(f.params["mps"])
            self.flyaway = (v * math.cos(d), v * math.sin(d), -float(f.params["up"]))
            self.flyaway_until, self.flyaway_takes_modes = until, True

    # ---------------------------------------------------------------- truth and main loop
    def _log_truth(self, now: float, force: bool = False) -> None:
        if self.truth is None or not (force or self.truth.due(now)):
            return
        lat, lon = ne_to_geo(self.home, self.pos[0], self.pos[1])
        g = self.gnss
        self.truth.write(now, self.pos, self.vel, lat, lon, self.home.alt - self.pos[2],
                         MODE_NAMES.get(self.mode, str(self.mode)), self.armed, self.landed, g.error(),
                         g.fix_type if self.ready else 0, g.h_acc, self.wind_now, self.battery.pct(),
                         math.degrees(self.yaw), self.stalled_s, self.images, self.gimbal_pitch, epoch=self.epoch())

    _steps = 0
    _sim_s = 0.0
    stalled_s = 0.0  # wall seconds the physics loop fell behind its schedule (a starved process)

    def step(self, dt: float) -> None:
        self._steps += 1
        self._sim_s += dt
        now = self.now()
        self._receive()
        self._apply_due_faults()
        self.gnss.step(now, dt)
        if self.flyaway is not None and now >= self.flyaway_until:
            self.flyaway = None  # the rogue stream stopped: the GCS's next setpoint (or GUID_TIMEOUT) takes over
        if self.flyaway is not None and self.mode == GUIDED and not self.landed:
            self._apply_target("vel", [0.0, 0.0, 0.0], list(self.flyaway), own=True)
        self._physics(now, dt)
        self._gimbal_step(dt)
        self._housekeeping(now, dt)
        self._fence_step(now)
        self.link.flush()
        self._stream(now)
        self._log_send_step()
        self._log_truth(now)
        self._log_onboard(now)

    def run(self, rate_hz: float = 50.0, announce=None) -> None:
        dt = 1.0 / rate_hz
        parent = os.getppid()
        next_t = self._run_started = time.monotonic()
        while True:
            self.step(dt * self.speedup)
            if announce and not self.ready_announced and self.ready:
                self.ready_announced = True
                announce()
            if self.detached_at is not None:
                # a detached vehicle ends once it is down, or after DETACHED_MAX_S whatever happens
                if (not self.armed and self.landed) or self.now() - self.detached_at > DETACHED_MAX_S:
                    return
            elif os.getppid() != parent:  # launcher gone: never outlive it
                return
            next_t += dt
            delay = next_t - time.monotonic()
            if delay > 0:
                select.select(self.link.sockets(), [], [], delay)
                # sleep out the rest of the tick so physics stays at its rate
                rest = next_t - time.monotonic()
                if rest > 0:
                    time.sleep(rest)
            else:  # starved: the physics lost -delay s of wall time (the vehicle flew that much less)
                self.stalled_s += -delay
                next_t = time.monotonic()

    def close(self) -> None:
        self._log_truth(self.now(), force=True)  # the last state (e.g. the disarm that ended the run)
        self.link.close()
        if self.card is not None:
            self.card.close()
        if self.truth:
            self.truth.close()


DETACHED_MAX_S = 600.0  # s a detached vehicle lives at most (never an orphan for ever)


def _quiet_stdio() -> None:
    """Point stdout/stderr at /dev/null (the pipe to a launcher that is going away would break)."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
    except OSError:
        pass


def _die_with_parent() -> None:
    """Linux: get SIGTERM when the launching process dies (no orphaned vehicles, ever)."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.vehicle", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sysid", type=int, required=True, help="the system id it answers as")
    ap.add_argument("--vehicle", type=int, default=None,
                    help="its number in the fleet (READY line, faults), by default its sysid")
    ap.add_argument("--mavlink", type=int, choices=(1, 2), default=None,
                    help="the MAVLink version it sends (default: 1 for --firmware solo, else 2)")
    ap.add_argument("--home", required=True, help="LAT,LON,ALT,HEADING (deg, deg, m AMSL, deg)")
    ap.add_argument("--gcs-port", type=int, required=True, help="UDP port on 127.0.0.1 the GCS listens on")
    ap.add_argument("--gcs-host", default="127.0.0.1")
    ap.add_argument("--firmware", choices=("4x", "solo"), default="4x",
                    help="4x: ArduCopter 4.7; solo: a 3DR Solo on OpenSolo 4 (ArduCopter 4.0, MAVLink 1, FENCE_POINT)")
    ap.add_argument("--gcs-sysid", type=int, default=255, help="initial MAV_GCS_SYSID / SYSID_MYGCS")
    ap.add_argument("--ready-delay", type=float, default=5.0, help="s from boot to GPS/EKF ready (real: ~42 s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--wind", default="0", help="SPEED[@FROM_DEG][,gust=G][,turb=T] (m/s, compass deg it blows from)")
    ap.add_argument("--air-seed", type=int, default=0, help="seed of the turbulence and gusts all vehicles of a fleet share")
    ap.add_argument("--battery", type=float, default=100.0, help="battery charge at boot, percent")
    ap.add_argument("--gnss", choices=GNSS_CLASSES, default="ideal",
                    help="GNSS receiver class (sitl/gnss.py): ideal (default), standalone, dgps, rtk")
    ap.add_argument("--sky-seed", type=int, default=0, help="seed of the error all receivers of a fleet share")
    ap.add_argument("--rtcm-log", default=None, help="file: CRC and arrival time of every RTCM frame (benchmarks)")
    ap.add_argument("--control-port", type=int, default=None, help="UDP control socket on 127.0.0.1")
    ap.add_argument("--truth-log", default=None, help="CSV file of the true state at 10 Hz")
    ap.add_argument("--scene", default=None, help="scene.json of what its camera sees (sitl.scene); with --images")
    ap.add_argument("--images", default=None, help="folder its camera writes its pictures to (GOPR0001.JPG ...)")
    ap.add_argument("--camera-clock-offset", type=float, default=0.0,
                    help="s its camera's clock is ahead of UTC (the EXIF capture times)")
    ap.add_argument("--log-dir", default=None, help="folder of its on-board DataFlash logs (N.BIN, one a boot)")
    ap.add_argument("--inject", action="append", default=[], help="fault spec (T from launch); repeatable")
    ap.add_argument("--param", action="append", default=[], help="NAME=VALUE parameter override; repeatable")
    ap.add_argument("--refuse-param", action="append", default=[], metavar="NAME[=VALUE]",
                    help="deny every write of this parameter (or only of VALUE, formatted as %%g), as ArduPilot "
                         "does one it will not set; repeatable")
    args = ap.parse_args(argv)
    _die_with_parent()
    try:
        lat, lon, alt, hdg = (float(x) for x in args.home.split(","))
        wind = parse_wind(args.wind)
        faults = [parse_fault(s) for s in args.inject]
    except (ValueError, FaultSpecError, WindSpecError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    number = args.sysid if args.vehicle is None else args.vehicle
    v = SimVehicle(sysid=args.sysid, home=Home(lat, lon, alt, hdg), gcs_addr=(args.gcs_host, args.gcs_port),
                   firmware=args.firmware, gcs_sysid=args.gcs_sysid, ready_delay=args.ready_delay, seed=args.seed,
                   wind=wind, air_seed=args.air_seed, battery_pct=args.battery, gnss=args.gnss, sky_seed=args.sky_seed, control_port=args.control_port, truth_log=args.truth_log,
                   faults=[f for f in faults if f.sysid == number], log_dir=args.log_dir,
                   refuse_params=tuple(args.refuse_param), mavlink_version=args.mavlink, vehicle=number)
    if args.scene and args.images:
        v.open_card(args.scene, args.images, args.camera_clock_offset)
    if args.rtcm_log:
        v.gnss.arrivals = open(args.rtcm_log, "w", buffering=1)
    for item in args.param:
        name, _, value = item.partition("=")
        if name not in v.params:
            print(f"error: unknown parameter {name!r}", file=sys.stderr)
            return 2
        v.params[name] = (float(value), v.params[name][1])
    print(f"vehicle {number} up: sysid {args.sysid}, MAVLink {1 if v.wire_v1 else 2} to udp "
          f"{args.gcs_host}:{args.gcs_port}", flush=True)

    import signal

    def _stop(*_):
        if v.detached_at is not None and v.armed:
            return  # detached and in the air: land on its own failsafe first (run() ends it then)
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, _stop)
    try:
        v.run(announce=lambda: print(f"vehicle {number} READY", flush=True))
    except (KeyboardInterrupt, SystemExit):
        pass
    finally:
        v.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
