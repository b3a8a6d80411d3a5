"""Real ArduCopter SITL against the simulated fleet, in the same wind, for every shipped mission.

    ARDUPILOT_SITL=…/arducopter python benchmarks/wind.py [--wind 6@200,turb=2] [--mission M …]

Each mission is flown twice with the commands a user runs: ``formation-gcs run M --sim --wind W``
(the simulated fleet) and ``formation-gcs sitl M --ardupilot BIN --wind W`` + ``formation-gcs run
M --fleet F`` (three real arducopter instances).  Printed per mission and fleet, as a markdown
table: the exit code, the outcome, how far the mission clock slipped behind the plan (the
latest t1-t4 minus its planned time, s), the largest tracking error and the smallest separation
the GCS measured (the same measure on both: the vehicles' own position estimates), and how each
vehicle ended.  Without the binary only the simulated fleet is flown.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the project's sitl package, not benchmarks/sitl.py
MISSIONS = ["bridge-alignment", "bridge-rotation", "bridge-shrink", "bridge-two-gaps", "bridge-three-gaps"]


def _cli(*args: str, timeout: float = 900, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, **kw)


def figures(log: Path, code: int) -> dict:
    """The row of one flight, from its summary.json."""
    s = json.loads((log / "summary.json").read_text())
    slips = [tr["actual"][k] - p for tr in s["transitions"] for k, p in tr["planned"].items() if k in tr["actual"]]
    ends = sorted(set(s.get("vehicles", {}).values()))
    return {"exit": code, "outcome": s["outcome"], "slip_s": max(slips) if slips else None,
            "tracking_m": s.get("max_tracking_error_m"), "min_sep_m": s.get("min_separation_m"),
            "left_armed": len(s.get("left_armed") or {}), "ends": "; ".join(e.split(":")[0] for e in ends)}


def fly_sim(mission: str, wind: str, out: Path) -> dict:
    log = out / f"sim-{mission}"
    p = _cli("run", f"missions/{mission}.yaml", "--sim", "--wind", wind, "--log", str(log), "--quiet")
    return figures(log, p.returncode)


def fly_sitl(mission: str, wind: str, out: Path, binary: str) -> dict:
    from tests.sitl_cli import sitl_cli

    log, fleet = out / f"sitl-{mission}", out / f"fleet-{mission}.yaml"
    with sitl_cli(ROOT / "missions" / f"{mission}.yaml", fleet, "--ardupilot", binary, "--wind", wind, ready_s=300):
        if not fleet.exists():
            raise RuntimeError(f"{mission}: the SITL fleet never became ready")
        p = _cli("run", f"missions/{mission}.yaml", "--fleet", str(fleet), "--log", str(log), "--quiet",
                 "--preflight-wait", "120")
    return figures(log, p.returncode)


def _f(v, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--wind", default="6@200,turb=2")
    ap.add_argument("--mission", action="append", default=None, help="a shipped mission's name; repeatable")
    ap.add_argument("--out", default=None, help="folder for the logs (default: a temporary one)")
    args = ap.parse_args()
    from sitl.fleet import find_arducopter

    binary = find_arducopter()
    out = Path(args.out or tempfile.mkdtemp(prefix="wind-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"wind {args.wind}; logs in {out}; real SITL: {binary or 'not found (simulated fleet only)'}", flush=True)
    print("| mission | fleet | exit | outcome | clock slip (s) | max tracking (m) | min separation (m) | ends |")
    print("|---|---|---|---|---|---|---|---|", flush=True)
    for mission in args.mission or MISSIONS:
        rows = [("simulated", fly_sim(mission, args.wind, out))]
        if binary:
            rows.append(("ArduCopter SITL", fly_sitl(mission, args.wind, out, binary)))
        for fleet, r in rows:
            print(f"| {mission} | {fleet} | {r['exit']} | {r['outcome']} | {_f(r['slip_s'], '.1f')} | "
                  f"{_f(r['tracking_m'], '.2f')} | {_f(r['min_sep_m'], '.2f')} | {r['ends']} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
