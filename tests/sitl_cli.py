"""``formation-gcs sitl`` as a test fixture: started, waited for until it writes its fleet file,
and always stopped (SIGTERM, then SIGKILL after 20 s).

It plans and proves the return before it starts the vehicles: 10-20 s on an idle machine, over
40 s in a loaded CI run (where a 40 s wait once ran out), so the wait for the fleet file is long;
it ends as soon as the file is there or the process has ended."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def sitl_cli(mission: str | Path, fleet_file: Path, *args: str, ready_s: float = 240.0):
    """Yield the running ``sitl`` process once ``fleet_file`` exists (or ``ready_s`` ran out, or
    the process ended: the caller asserts on the file)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "gcs.cli", "sitl", str(mission), "--fleet-out", str(fleet_file),
                          *args], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + ready_s
        while not fleet_file.exists() and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.2)
        yield p
    finally:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
