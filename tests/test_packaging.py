"""The project installs as a wheel (issue 28, item 1): every subpackage ships, and the installed
copy, not the checkout, runs ``--help``, ``--version`` and ``plan`` from outside the checkout;
``plan`` without loading MAVSDK."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tracked_copy(dest: Path) -> Path:
    """The checkout's tracked files under dest: the wheel is built from what git holds, and no
    build/ folder is left in (or reused from) the checkout."""
    files = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, check=True,
                           timeout=60).stdout.decode().split("\0")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


@pytest.mark.slow
def test_the_wheel_ships_every_package_and_runs_from_outside_the_checkout(tmp_path):
    src = _tracked_copy(tmp_path / "src")
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "dist"),
                            str(src)], capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr[-2000:]
    wheel = next((tmp_path / "dist").glob("formation_gcs-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for pkg in ("planning", "gcs", "gcs/cli", "gcs/tui", "sitl", "wire"):
        assert f"{pkg}/__init__.py" in names, (pkg, sorted({n.split('/')[0] for n in names}))
    assert any(n.endswith("entry_points.txt") for n in names)
    target = tmp_path / "installed"
    inst = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
                           str(wheel)], capture_output=True, text=True, timeout=300)
    assert inst.returncode == 0, inst.stderr[-2000:]
    away = tmp_path / "elsewhere"
    away.mkdir()
    env = dict(os.environ, PYTHONPATH=str(target))  # the installed copy first, ahead of the checkout's

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "gcs.cli", *args], cwd=away, env=env, capture_output=True,
                              text=True, timeout=300)

    where = subprocess.run([sys.executable, "-c", "import gcs.cli, gcs.tui, wire; print(gcs.cli.__file__)"], cwd=away,
                           env=env, capture_output=True, text=True, timeout=60)
    assert where.returncode == 0 and where.stdout.strip().startswith(str(target)), where.stdout + where.stderr
    assert cli("--version").stdout.strip() == "formation-gcs 0.1.0"
    helped = cli("--help")
    assert helped.returncode == 0 and "exit codes:" in helped.stdout and "7  a vehicle was left armed" in helped.stdout
    # planning needs no link: `plan` loads no MAVSDK (issue 28, item 6)
    planned = subprocess.run([sys.executable, "-c", "import sys; from gcs.cli.main import main; rc = main(sys.argv[1:]); "
                              "print('MAVSDK loaded' if 'mavsdk' in sys.modules else 'no MAVSDK'); sys.exit(rc)",
                              "plan", str(ROOT / "missions" / "bridge-alignment.yaml"), "--out", str(tmp_path / "plan"),
                              "--no-plots"], cwd=away, env=env, capture_output=True, text=True, timeout=300)
    assert planned.returncode == 0, planned.stdout[-1000:] + planned.stderr[-2000:]
    assert planned.stdout.strip().endswith("no MAVSDK"), planned.stdout[-300:]
    assert (tmp_path / "plan" / "report.json").exists()
