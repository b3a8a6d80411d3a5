"""Launch a fleet of vehicles, simulated or real ArduPilot SITL, one process each.

Both launchers start N processes (sysids 1..N), each pushing MAVLink over UDP to its own port
on 127.0.0.1, and describe them in the *fleet file* that ``formation-gcs run --fleet`` reads::

    gcs_sysid: 255
    vehicles:
      - {name: sim-1, sysid: 1, url: "udpin://127.0.0.1:14551", slot: 0, control: "127.0.0.1:15551"}

``control`` (simulated vehicles only) is the fault-injection socket.  Children get SIGTERM
when the launcher dies (PR_SET_PDEATHSIG) and also exit on their own when their parent
changes, so no vehicle outlives its launcher.  Nothing here imports the GCS.
"""

from __future__ import annotations

import logging
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from wire.ardupilot import param_name

from .conditions import Conditions
from .faults import Fault
from .wind import CALM, WindSpec

log = logging.getLogger(__name__)


@dataclass
class VehicleSpec:
    """One vehicle to launch: identity, home (deg, deg, m AMSL, deg) and ports."""

    sysid: int
    home: tuple[float, float, float, float]
    gcs_port: int
    slot: int
    control_port: int | None = None
    name: str = ""
    truth_log: str | None = None
    images: str | None = None      # folder its camera writes its pictures to (with the fleet's scene)
    mav_sysid: int | None = None   # the system id it answers as, when not ``sysid`` (a Solo: 1)
    mavlink: int | None = None     # the MAVLink version its link speaks, when the fleet file should say

    def __post_init__(self):
        self.name = self.name or f"sim-{self.sysid}"


PORT_RANGE = (20000, 32000)  # where fleets' ports are drawn: below Linux's ephemeral range (32768-60999)


def _ephemeral_low() -> int:
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


_RESERVED: dict[int, socket.socket] = {}  # port -> this process's reservation of it (see free_udp_ports)


def _reserve(port: int) -> bool:
    """Reserve ``port`` for this machine's fleets: a Linux abstract UNIX socket named for it,
    which no other process can bind while this one (or a child it was passed to) holds it, and
    which goes with the last process holding it, however it ends.  Elsewhere: always True."""
    if not sys.platform.startswith("linux"):
        return True
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        s.bind(f"\0formation-gcs/udp-port/{port}")
    except OSError:
        s.close()
        return False
    _RESERVED[port] = s
    return True


def reservation_fds(ports) -> list[int]:
    """The file descriptors of this process's reservations of ``ports`` (to pass to a child
    process, so that the reservation lasts as long as the vehicle using the port)."""
    return [_RESERVED[p].fileno() for p in ports if p in _RESERVED]


def release_ports(ports) -> None:
    """Give up this process's reservations of ``ports`` (children passed them keep theirs)."""
    for p in ports:
        s = _RESERVED.pop(p, None)
        if s is not None:
            s.close()


def free_udp_ports(n: int) -> list[int]:
    """n distinct UDP ports on 127.0.0.1 that are free right now and reserved for the caller
    (:func:`_reserve`), drawn at random below the kernel's ephemeral range.

    A port the kernel hands out by itself (port 0) may be handed to any other socket, such as a
    vehicle's or MAVSDK's client socket, before this fleet binds it; outside the ephemeral range
    only another fleet can take it.  A free port is not yet a bound one: between the draw and the
    bind (the vehicles' start, MAVSDK's connection: seconds) another fleet starting at the same
    time could draw it too, and a CI run of parallel rehearsals did ("Address already in use").
    The reservation closes that window for every fleet on this machine: a port reserved by a
    live launcher or vehicle is never drawn again until they are gone.  Release with
    :func:`release_ports` (a fleet's :meth:`_Fleet.stop` does)."""
    lo, hi = PORT_RANGE[0], min(PORT_RANGE[1], _ephemeral_low())
    rng = random.SystemRandom()
    ports: list[int] = []
    for _ in range(200 * max(n, 1)):
        if len(ports) == n:
            break
        port = rng.randrange(lo, hi)
        if port in ports or port in _RESERVED or not _reserve(port):
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                release_ports([port])
                continue
        ports.append(port)
    if len(ports) < n:
        release_ports(ports)
        raise OSError(f"no {n} free UDP ports in {lo}-{hi} on 127.0.0.1")
    return ports


def _preexec() -> None:
    os.setsid()  # own process group: a Ctrl-C in the terminal reaches the launcher only
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class _Fleet:
    """Common process management; subclasses build each vehicle's command line."""

    def __init__(self, specs: list[VehicleSpec], gcs_sysid: int = 255):
        self.specs = specs
        self.gcs_sysid = gcs_sysid
        self.procs: dict[int, subprocess.Popen] = {}
        self.ready: dict[int, threading.Event] = {s.sysid: threading.Event() for s in specs}
        self.output: dict[int, list[str]] = {s.sysid: [] for s in specs}
        self.detached: set[int] = set()  # vehicles left to land on their own (SimFleet.release)
        self.scene: str | Path | None = None  # scene.json of the vehicles that render pictures (SimFleet only)

    def command(self, spec: VehicleSpec) -> tuple[list[str], str | None]:
        raise NotImplementedError

    def ready_marker(self, spec: VehicleSpec) -> str:
        raise NotImplementedError

    def start(self) -> None:
        for spec in self.specs:
            cmd, cwd = self.command(spec)
            p = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                 preexec_fn=_preexec, bufsize=1,
                                 pass_fds=reservation_fds([spec.gcs_port, spec.control_port]))
            self.procs[spec.sysid] = p
            threading.Thread(target=self._reader, args=(spec, p), daemon=True).start()

    def _reader(self, spec: VehicleSpec, p: subprocess.Popen) -> None:
        marker = self.ready_marker(spec)
        assert p.stdout is not None
        for line in p.stdout:
            buf = self.output[spec.sysid]
            buf.append(line.rstrip())
            del buf[:-200]
            if marker in line:
                self.ready[spec.sysid].set()

    def wait_ready(self, timeout: float, skip: frozenset[int] = frozenset()) -> list[int]:
        """Wait until every vehicle (but those in ``skip``) is ready to arm; returns the sysids
        that are not (empty = all)."""
        deadline = time.monotonic() + timeout
        waited = {s: ev for s, ev in self.ready.items() if s not in skip}
        for ev in waited.values():
            ev.wait(max(0.0, deadline - time.monotonic()))
        return [s for s, ev in waited.items() if not ev.is_set()]

    def dead(self) -> dict[int, int]:
        """sysid -> exit code of vehicles whose process has ended."""
        return {s: p.returncode for s, p in self.procs.items() if p.poll() is not None}

    def fleet_dict(self) -> dict:
        vehicles = []
        for s in self.specs:
            v = {"name": s.name, "sysid": s.mav_sysid or s.sysid, "url": f"udpin://127.0.0.1:{s.gcs_port}",
                 "slot": s.slot}
            if s.mavlink is not None:
                v["mavlink"] = s.mavlink
            if s.control_port is not None:
                v["control"] = f"127.0.0.1:{s.control_port}"
            if s.truth_log:
                v["truth_log"] = s.truth_log
            if s.images and self.scene:
                v["images"] = s.images
            vehicles.append(v)
        return {"gcs_sysid": self.gcs_sysid, "vehicles": vehicles}

    def write_fleet_file(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(yaml.safe_dump(self.fleet_dict(), sort_keys=False))
        return path

    def stop(self, timeout: float = 3.0) -> None:
        """SIGTERM every vehicle (but the detached ones), then SIGKILL what is left after ``timeout`` s."""
        procs = {s: p for s, p in self.procs.items() if s not in self.detached}
        for p in procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout
        for key, p in procs.items():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("simulated %s did not end on SIGTERM within %.1f s: killed",
                            "RTK base" if key == BASE_KEY else f"vehicle {key}", timeout)
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
        # the ports go back (a detached vehicle keeps the reservation passed to it until it exits)
        release_ports([port for s in self.specs for port in (s.gcs_port, s.control_port)])

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()


def parse_refusals(items: list[str]) -> dict[int, list[str]]:
    """``SYSID:NAME`` items (a simulated vehicle that denies every write of parameter NAME) or
    ``SYSID:NAME=VALUE`` (only writes of that value) by sysid; ValueError naming a malformed item."""
    out: dict[int, list[str]] = {}
    for item in items:
        sysid, sep, spec = item.partition(":")
        name, eq, value = spec.partition("=")
        bad = not sep or not sysid.strip().isdigit() or not name.strip()
        if eq and not bad:
            try:
                value = f"{float(value):g}"
            except ValueError:
                bad = True
        if bad:
            raise ValueError(f"--sim-refuse-param {item!r}: expected SYSID:NAME or SYSID:NAME=VALUE, e.g. "
                             "2:FENCE_ENABLE or 2:FS_GCS_ENABLE=7")
        out.setdefault(int(sysid), []).append(name.strip().upper() + (f"={value}" if eq else ""))
    return out


class SimFleet(_Fleet):
    """Simulated vehicles (:mod:`sitl.vehicle`), each with a control socket for faults."""

    def __init__(self, specs: list[VehicleSpec], *, firmware: str = "4x", gcs_sysid: int = 255,
                 ready_delay: float = 5.0, faults: list[Fault] | None = None, seed: int = 0,
                 wind: WindSpec = CALM, gnss: str = "ideal", params: list[str] | None = None,
                 battery_pct: float = 100.0,
                 rtk_base_at: tuple[float, float, float] | None = None, vehicle_args: list[str] | None = None,
                 base_args: list[str] | None = None, onboard_logs: Path | None = None,
                 refuse_params: list[str] | None = None, scene: str | Path | None = None):
        super().__init__(specs, gcs_sysid)
        self.scene = scene  # scene.json (sitl.scene): the vehicles with an ``images`` folder write their pictures
        # each vehicle's on-board DataFlash logs: onboard_logs/vehicle-N/ (a temporary folder, gone
        # with the fleet, when not named)
        self._logs_temporary = onboard_logs is None
        self.onboard_logs = Path(onboard_logs) if onboard_logs else Path(tempfile.mkdtemp(prefix="formation-sim-logs-"))
        # a simulated RTK base (sitl.rtk_base) at (lat, lon, alt AMSL): process key BASE_KEY
        self.rtk_base_at = rtk_base_at
        self.vehicle_args = vehicle_args or []  # extra arguments, "{sysid}" replaced (benchmarks)
        self.base_args = base_args or []
        self.rtk_url: str | None = None
        self.rtk_control_port: int | None = None
        if rtk_base_at is not None:
            self.rtk_control_port = free_udp_ports(1)[0]
            self.ready[BASE_KEY] = threading.Event()
            self.output[BASE_KEY] = []
        self.firmware, self.ready_delay, self.seed = firmware, ready_delay, seed
        self.faults = faults or []
        self.conditions = Conditions(wind, gnss, battery_pct)
        self.params = params or []
        self.refuse_params = parse_refusals(refuse_params or [])  # sysid -> parameter names it will not set
        ports = free_udp_ports(sum(1 for s in specs if s.control_port is None))
        for s in specs:
            if s.control_port is None:
                s.control_port = ports.pop()
            if firmware == "solo":  # stock Solos: every one system id 1, MAVLink 1 on its link
                s.mav_sysid = 1 if s.mav_sysid is None else s.mav_sysid
                s.mavlink = 1 if s.mavlink is None else s.mavlink

    def command(self, spec):
        cmd = [sys.executable, "-m", "sitl.vehicle", "--sysid", str(spec.mav_sysid or spec.sysid),
               "--vehicle", str(spec.sysid), *(["--mavlink", str(spec.mavlink)] if spec.mavlink else []),
               "--home=" + ",".join(f"{v:.8f}" for v in spec.home), "--gcs-port", str(spec.gcs_port),
               "--firmware", self.firmware, "--gcs-sysid", str(self.gcs_sysid), "--ready-delay", str(self.ready_delay),
               "--seed", str(self.seed * 100 + spec.sysid), *self.conditions.vehicle_args(),
               "--sky-seed", str(self.seed), "--air-seed", str(self.seed), "--control-port", str(spec.control_port)]
        if spec.truth_log:
            cmd += ["--truth-log", spec.truth_log]
        if spec.images and self.scene:
            cmd += ["--scene", str(self.scene), "--images", spec.images]
        cmd += ["--log-dir", str(self.onboard_logs / f"vehicle-{spec.sysid}")]
        for f in self.faults:
            if f.sysid == spec.sysid:
                cmd += ["--inject", f.to_spec()]
        for p in self.params:
            cmd += ["--param", p]
        for name in self.refuse_params.get(spec.sysid, ()):
            cmd += ["--refuse-param", name]
        cmd += [a.replace("{sysid}", str(spec.sysid)) for a in self.vehicle_args]
        return cmd, str(Path(__file__).resolve().parents[1])

    def ready_marker(self, spec):
        return f"vehicle {spec.sysid} READY"

    def stop(self, timeout: float = 3.0) -> None:
        super().stop(timeout)
        release_ports([self.rtk_control_port])
        if self._logs_temporary and not self.detached:  # a detached vehicle still writes its log
            shutil.rmtree(self.onboard_logs, ignore_errors=True)

    def start(self) -> None:
        super().start()
        if self.rtk_base_at is None:
            return
        lat, lon, alt = self.rtk_base_at
        cmd = [sys.executable, "-m", "sitl.rtk_base", "--lat", f"{lat:.8f}", "--lon", f"{lon:.8f}", "--alt",
               f"{alt:.2f}", "--port", "0", "--seed", str(self.seed), "--control-port", str(self.rtk_control_port)]
        for f in self.faults:
            if f.sysid == BASE_KEY:
                cmd += ["--inject", f.to_spec()]
        cmd += self.base_args
        p = subprocess.Popen(cmd, cwd=str(Path(__file__).resolve().parents[1]), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, preexec_fn=_preexec, bufsize=1,
                             pass_fds=reservation_fds([self.rtk_control_port]))
        self.procs[BASE_KEY] = p
        threading.Thread(target=self._base_reader, args=(p,), daemon=True).start()

    def _base_reader(self, p: subprocess.Popen) -> None:
        assert p.stdout is not None
        for line in p.stdout:
            buf = self.output[BASE_KEY]
            buf.append(line.rstrip())
            del buf[:-200]
            if line.startswith("rtk base up: "):
                self.rtk_url = line.split(": ", 1)[1].strip()
            if "rtk base READY" in line:
                self.ready[BASE_KEY].set()

    def fleet_dict(self) -> dict:
        d = super().fleet_dict()
        if self.rtk_url:
            d["rtk"] = self.rtk_url
            d["rtk_control"] = f"127.0.0.1:{self.rtk_control_port}"
        return d

    def release(self, timeout: float = 0.5) -> list[int]:
        """Detach every vehicle still running: an armed one outlives this launcher until it has
        landed and disarmed on its own (its GCS failsafe), then exits; one on the ground exits.
        Returns the sysids detached while armed, which :meth:`stop` then leaves alone."""
        armed = []
        for spec in self.specs:
            p = self.procs.get(spec.sysid)
            if p is None or p.poll() is not None:
                continue
            try:
                reply = self.control(spec.sysid, "detach", timeout)
            except OSError:
                continue
            if reply.startswith("ok detached") and "armed=1" in reply:
                self.detached.add(spec.sysid)  # on the ground, a detached vehicle just exits
                armed.append(spec.sysid)
        return armed

    def control(self, sysid: int, line: str, timeout: float = 1.0) -> str:
        """Send a control-socket command (``inject SPEC``, ``state``, ``ping``) and return the reply."""
        spec = next(s for s in self.specs if s.sysid == sysid)
        return send_control(f"127.0.0.1:{spec.control_port}", line, timeout)


BASE_KEY = 0  # the simulated RTK base among a SimFleet's processes (vehicles have sysids 1..254)


def send_control(address: str, line: str, timeout: float = 1.0) -> str:
    """One request/reply on a simulated vehicle's control socket (``host:port``)."""
    host, port = address.rsplit(":", 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout)
        s.sendto(line.encode(), (host, int(port)))
        data, _ = s.recvfrom(4096)
    return data.decode()


# --------------------------------------------------------------------------- real ArduPilot SITL
def find_arducopter(explicit: str | None = None) -> str | None:
    """The arducopter SITL binary: the given path, $ARDUPILOT_SITL, or ``arducopter`` on PATH."""
    for cand in (explicit, os.environ.get("ARDUPILOT_SITL"), shutil.which("arducopter")):
        if cand and os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    return None


def copter_defaults_for(binary: str) -> Path | None:
    """``…/build/sitl/bin/arducopter`` -> ``…/Tools/autotest/default_params/copter.parm``."""
    p = Path(binary).resolve()
    for up in p.parents:
        cand = up / "Tools" / "autotest" / "default_params" / "copter.parm"
        if cand.is_file():
            return cand
    return None


class ArduPilotFleet(_Fleet):
    """Real ``arducopter`` SITL instances, each in its own working directory."""

    def __init__(self, specs: list[VehicleSpec], *, binary: str, defaults: str | None = None, firmware: str = "4x",
                 gcs_sysid: int = 255, fs_gcs_enable: int = 1, fs_gcs_timeout: float = 5.0, gnss: str = "ideal",
                 wind: WindSpec = CALM, battery_pct: float = 100.0, telemetry_serial: int = 0):
        """``telemetry_serial``: the SITL serial port the GCS's link is on.  0 (SERIAL0, the
        default) is ArduPilot's MAVLink channel 0, which always accepts unsigned frames (USB on a
        flight controller, held to be secure); 2 puts the link on SERIAL2 (channel 1, as a
        telemetry radio is), where a signed vehicle refuses them, with SERIAL0 left listening on
        TCP unused."""
        super().__init__(specs, gcs_sysid)
        if telemetry_serial not in (0, 2):
            raise ValueError(f"telemetry_serial must be 0 or 2, not {telemetry_serial}")
        self.telemetry_serial = telemetry_serial
        # the day's conditions as ArduPilot's own SIM_* parameters (ConditionsError if it has none)
        self.conditions = Conditions(wind, gnss, battery_pct)
        self.sim_params, self.notes = self.conditions.ardupilot_params()
        self.binary = binary
        self.defaults = Path(defaults) if defaults else copter_defaults_for(binary)
        if self.defaults is None:
            raise FileNotFoundError(f"no copter.parm found above {binary}; pass --ardupilot-defaults")
        self.firmware = firmware
        self.fs = (fs_gcs_enable, fs_gcs_timeout)
        if firmware == "solo":
            for s in specs:
                s.mav_sysid = 1 if s.mav_sysid is None else s.mav_sysid
                s.mavlink = 1 if s.mavlink is None else s.mavlink
        self.workdir = Path(tempfile.mkdtemp(prefix="formation-sitl-"))

    def extra_params(self, spec: VehicleSpec) -> str:
        # the binary's own parameter names; --firmware solo makes the link Solo-shaped: every
        # instance system id 1 and its telemetry port MAVLink 1 (SERIAL0_PROTOCOL 1)
        n = {key: param_name(key, "4x") for key in ("sysid", "gcs_sysid", "stream")}
        lines = [f"{n['sysid']} {spec.mav_sysid or spec.sysid}", f"{n['gcs_sysid']} {self.gcs_sysid}",
                 f"FS_GCS_ENABLE {self.fs[0]}", f"FS_GCS_TIMEOUT {self.fs[1]}"]
        port = self.telemetry_serial
        lines.append(f"SERIAL{port}_PROTOCOL {1 if self.firmware == 'solo' else 2}")
        # ArduPilot's own simulated gimbal (Tools/autotest/default_params/copter-gimbal.parm: a servo
        # mount on outputs 5-7) and a servo camera triggered on output 8, so the pictures the GCS
        # takes are the firmware's, confirmed by its own CAMERA_FEEDBACK
        lines += [f"{param_name('mount_type', '4x')} 1", "SERVO5_FUNCTION 8", "SERVO6_FUNCTION 7", "SERVO7_FUNCTION 6",
                  f"{param_name('camera_type', '4x')} 1", "SERVO8_FUNCTION 10"]
        lines += [f"{name} {value:g}" for name, value in self.sim_params.items()]
        stream = n["stream"] if port == 0 else "MAV2_{}"  # the link's MAVLink channel: 0, or 1 on SERIAL2
        for group, rate in (("POSITION", 10), ("EXTRA1", 10), ("EXTRA2", 4), ("EXT_STAT", 2), ("EXTRA3", 2)):
            lines.append(f"{stream.format(group)} {rate}")
        return "\n".join(lines) + "\n"

    def param_file(self, spec: VehicleSpec) -> Path:
        """The parameter file this fleet writes for ``spec`` (over the copter defaults)."""
        return self.workdir / f"vehicle-{spec.sysid}" / "formation.parm"

    def command(self, spec):
        wd = self.workdir / f"vehicle-{spec.sysid}"
        wd.mkdir(parents=True, exist_ok=True)
        extra = self.param_file(spec)
        extra.write_text(self.extra_params(spec))
        home = ",".join(f"{v:.8f}" for v in spec.home)
        cmd = [self.binary, "-I", str(spec.sysid - 1), f"--home={home}", "--model", "x", "-w",
               "--defaults", f"{self.defaults},{extra}", "--sysid", str(spec.mav_sysid or spec.sysid),
               *(["--serial0", f"udpclient:127.0.0.1:{spec.gcs_port}", "--serial1", "none", "--serial2", "none"]
                 if self.telemetry_serial == 0 else
                 ["--serial0", "tcp:0", "--serial1", "none", "--serial2", f"udpclient:127.0.0.1:{spec.gcs_port}"])]
        return cmd, str(wd)

    def ready_marker(self, spec):
        # any output: the instance is up.  Whether it is ready to *arm* (GPS, EKF, home: about 42 s
        # from a cold start) is for the GCS's preflight to find out, as with real aircraft.
        return ""

    def stop(self, timeout: float = 3.0) -> None:
        super().stop(timeout)
        shutil.rmtree(self.workdir, ignore_errors=True)
