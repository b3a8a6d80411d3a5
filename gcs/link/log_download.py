"""Each vehicle's own on-board (DataFlash) logs, downloaded after the flight through the fleet
link (MAVSDK's log-files plugin), one vehicle after the other, each file retried on a flaky link.

Files land in ``OUT/<vehicle name>/<log id>.BIN`` (``.part`` while downloading: a file that is
there under its name is whole).  A file already there with the size the vehicle reports is not
fetched again, so a second run after a broken link only fetches what is missing.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .fleet_link import FleetLink

RETRIES = 3
# the log list is asked for more often: over a link losing 10 % of packets three attempts of
# MAVSDK's get_entries all timed out once in a fresh-clone CI (2026-12-25), and another attempt
# costs one request
LIST_RETRIES = 6


@dataclass
class Downloaded:
    vehicle: str
    sysid: int
    files: list[Path] = field(default_factory=list)
    skipped: list[Path] = field(default_factory=list)  # already whole on disk
    error: str | None = None


async def download_fleet_logs(link: FleetLink, out: Path, *, last_only: bool = False, retries: int = RETRIES,
                              on_progress: Callable[[str, int, float], None] | None = None,
                              say: Callable[[str], None] = print) -> list[Downloaded]:
    """Download every discovered vehicle's logs (``last_only``: its newest) into ``out``."""
    results = []
    for sysid, vl in sorted(link.vehicles.items()):
        name = vl.cfg.name
        res = Downloaded(name, sysid)
        results.append(res)
        folder = out / name
        folder.mkdir(parents=True, exist_ok=True)
        entries = None
        list_retries = max(retries, LIST_RETRIES)
        for attempt in range(1, list_retries + 1):
            try:
                entries = await link.log_entries(sysid)
                break
            except (asyncio.TimeoutError, Exception) as exc:  # noqa: BLE001 - retried, then named; the next vehicle goes on
                say(f"{name}: log list attempt {attempt}/{list_retries} failed ({type(exc).__name__}: {exc})")
                if attempt == list_retries:
                    res.error = (f"{name} (sysid {sysid}): the log list did not come after {list_retries} attempts "
                                 f"({type(exc).__name__}: {exc})")
        if entries is None:
            continue
        entries = [e for e in entries if e.size_bytes > 0]
        if last_only:
            entries = entries[-1:]
        if not entries:
            say(f"{name}: no logs on board")
        for e in entries:
            dest = folder / f"{e.id}.BIN"
            if dest.is_file() and dest.stat().st_size == e.size_bytes:
                res.skipped.append(dest)
                continue
            part = dest.with_suffix(".part")
            say(f"{name}: downloading log {e.id} ({e.size_bytes / 1000:.0f} kB) into {dest}")
            for attempt in range(1, retries + 1):
                try:
                    await link.download_log(sysid, e, part, on_progress=(
                        (lambda f, _n=name, _i=e.id: on_progress(_n, _i, f)) if on_progress else None))
                    part.replace(dest)
                    res.files.append(dest)
                    break
                except (asyncio.TimeoutError, Exception) as exc:  # noqa: BLE001 - retried, then named
                    say(f"{name}: log {e.id} attempt {attempt}/{retries} failed ({type(exc).__name__}: {exc})")
                    if attempt == retries:
                        res.error = f"{name} (sysid {sysid}): log {e.id} not downloaded after {retries} attempts"
    return results
