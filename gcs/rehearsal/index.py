"""Whether a plan was rehearsed: the rehearsals (``rehearsal.json`` of ``formation-gcs
rehearse``) under a folder the operator names that flew the same plan digest."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

MAX_FILES = 2000  # a folder the operator names, not a disk to crawl


@dataclass(frozen=True)
class RehearsalMatch:
    path: Path
    runs: int
    completed: int
    failures: int   # runs whose true separation fell below 2 r_Q or that struck an obstacle

    def describe(self) -> str:
        verdict = "FAILED" if self.failures else "ok"
        return (f"{verdict}: {self.completed}/{self.runs} completed"
                + (f", {self.failures} unsafe" if self.failures else "") + f" ({self.path})")


def find_rehearsals(folder: Path, digest: str) -> list[RehearsalMatch]:
    """Rehearsals of ``digest`` under ``folder`` (newest first).  Unreadable files are skipped."""
    out = []
    paths = sorted(Path(folder).rglob("rehearsal.json"), key=lambda p: p.stat().st_mtime, reverse=True)
    for p in paths[:MAX_FILES]:
        try:
            data = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue
        if not isinstance(data, dict) or data.get("plan_digest") != digest:
            continue
        totals = data.get("totals", {})
        out.append(RehearsalMatch(p, int(totals.get("runs", 0)), int(totals.get("completed", 0)),
                                  int(totals.get("failures", 0))))
    return out


def rehearsal_status(folder: Path | None, digest: str | None) -> str:
    """One line for the operator: whether (and how) this plan was rehearsed."""
    if folder is None or digest is None:
        return "not checked (give --rehearsals DIR)"
    found = find_rehearsals(folder, digest)
    if not found:
        return f"NOT rehearsed (no rehearsal of digest {digest[:12]} under {folder})"
    return found[0].describe() + (f"; {len(found) - 1} more" if len(found) > 1 else "")
