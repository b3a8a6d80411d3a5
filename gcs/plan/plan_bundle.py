"""Approved plans: the plan bundle ``formation-gcs plan --out DIR`` writes, and flying it.

A bundle is the folder of a planned mission (plan.json, report.json, trajectories, plots) plus:

- ``inputs/``: byte-for-byte copies of the mission file and its site file;
- ``trajectories.npz``: every UAV's sampled trajectory (mission clock s, ENU m and m/s), exact;
- ``bundle.json``: the inputs (file names, paths and SHA-256, the planner settings with the seed,
  the project version), their **digest** (SHA-256 of those inputs, without paths, so the same
  inputs planned anywhere give the same digest), what the plan was checked against (limits,
  t1-t4, verdict) and the SHA-256 of every file of the bundle.

Flying a bundle (:func:`load_bundle`) checks, in this order, and refuses by name
(:class:`PlanBundleError`, bad input) when any fails: every file is there and unchanged; the
digest is the digest of the recorded inputs; the mission and site files where they were planned
from have not changed (a file no longer there is fine: the bundle's copy is flown); this is the
project version that planned it; planning the bundle's own inputs again gives the bundle's
trajectories (to 1 µm).  The flight then flies the bundle's trajectories.  ``replan=True`` plans
afresh from the mission file where it is now and says so (the logs carry the new digest and the
bundle's as ``replaced``).

Every plan, bundled or not, carries a :class:`Provenance` whose digest goes into ``events.jsonl``
and ``summary.json``: a rehearsal and a flight of the same inputs show the same digest.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from planning.mission import Mission
from planning.mission_files import load_mission, site_file

from .mission_plan import MissionPlan, plan_mission

BUNDLE_FILE = "bundle.json"
FORMAT = 1
SAME_TRAJECTORY_M = 1e-6  # re-planned trajectories must match the bundle's to this (m, m/s)


class PlanBundleError(ValueError):
    """A plan bundle that cannot be flown; the message names the folder, the file and why."""


@dataclass(frozen=True)
class Provenance:
    """Where a plan came from.  ``digest``: SHA-256 (hex) of its inputs."""

    digest: str
    source: str                # "mission file PATH", "plan bundle DIR", "replanned from PATH"
    inputs: dict
    bundle: str | None = None  # the bundle folder flown (or set aside by --replan)
    replaced: str | None = None  # --replan: the digest of the bundle that was not flown

    @property
    def short(self) -> str:
        return self.digest[:12]

    def to_dict(self) -> dict:
        return asdict(self)


def project_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("formation-gcs")
    except PackageNotFoundError:
        return "unknown"


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def _file_entry(path: Path | None) -> dict | None:
    if path is None:
        return None
    return {"name": path.name, "path": str(path.resolve()), "sha256": sha256_file(path)}


def plan_inputs(mission_path: Path, mission: Mission, seed: int | None) -> dict:
    """The inputs of a plan: mission and site files (name, absolute path, SHA-256), the planner
    settings with the seed in effect, and the project version."""
    planner = mission.planner.model_dump(mode="json")
    if seed is not None:
        planner["seed"] = int(seed)
    return {"mission": _file_entry(Path(mission_path)), "site": _file_entry(site_file(mission_path)),
            "planner": planner, "version": project_version()}


def inputs_digest(inputs: dict) -> str:
    """SHA-256 of the inputs that decide the plan: the files' contents (not where they lie), the
    planner settings and seed, the version."""
    key = {"mission": inputs["mission"]["sha256"],
           "site": inputs["site"]["sha256"] if inputs.get("site") else None,
           "planner": inputs["planner"], "version": inputs["version"]}
    return hashlib.sha256(json.dumps(key, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def plan_file(mission_path: str | Path, *, seed: int | None = None, callback=None,
              source: str | None = None) -> MissionPlan:
    """Load and plan a mission file; the plan carries its provenance.  MissionError on bad input."""
    mission_path = Path(mission_path)
    mission = load_mission(mission_path)
    mp = plan_mission(mission, seed=seed, callback=callback)
    inputs = plan_inputs(mission_path, mission, seed)
    mp.provenance = Provenance(digest=inputs_digest(inputs), source=source or f"mission file {mission_path}",
                               inputs=inputs)
    return mp


# --------------------------------------------------------------------------- writing
def _save_trajectories(mp: MissionPlan, path: Path) -> None:
    tr = mp.trajectories
    np.savez(path, t=tr.t, pos=tr.pos, vel=tr.vel, phase=tr.phase)


def write_bundle(mp: MissionPlan, out: Path, written: list[Path]) -> Path:
    """Make ``out`` (where the plan's files ``written`` already are) a bundle; returns bundle.json."""
    prov = mp.provenance
    if prov is None:
        raise ValueError("write_bundle needs a plan made by plan_file (it carries the inputs)")
    inputs_dir = out / "inputs"
    if inputs_dir.exists():
        shutil.rmtree(inputs_dir)
    inputs_dir.mkdir(parents=True)
    files = list(written)
    for key in ("mission", "site"):
        entry = prov.inputs.get(key)
        if entry:
            dest = inputs_dir / f"{key}-{entry['name']}"
            shutil.copyfile(entry["path"], dest)
            files.append(dest)
    npz = out / "trajectories.npz"
    _save_trajectories(mp, npz)
    files.append(npz)
    m, c = mp.mission, mp.check
    data = {
        "format": FORMAT,
        "digest": prov.digest,
        "inputs": prov.inputs,
        "plan": {
            "mission": m.name,
            "feasible": mp.feasible,
            "reasons": mp.reasons,
            "duration_s": mp.trajectories.duration_s,
            "transitions": [{"between": list(tr.labels), "shape": tr.shape.kind, **tr.times}
                            for tr in mp.trajectories.transitions],
            "checked_against": {"constraints": m.constraints.model_dump(mode="json"),
                                "inspection": m.inspection.model_dump(mode="json"),
                                "execution": m.execution.model_dump(mode="json")},
            "min_separation_m": c.min_separation_m,
            "min_obstacle_clearance_m": c.min_obstacle_clearance_m,
            "positioning": mp.positioning.to_dict(),
        },
        "files": {str(p.relative_to(out)): sha256_file(p) for p in sorted(set(files))},
    }
    path = out / BUNDLE_FILE
    path.write_text(json.dumps(data, indent=2, allow_nan=True))
    return path


# --------------------------------------------------------------------------- reading
def read_bundle(folder: str | Path) -> dict:
    """bundle.json of ``folder``, with every file it lists checked (PlanBundleError if not)."""
    folder = Path(folder)
    where = f"plan bundle {folder}"
    if not folder.is_dir():
        raise PlanBundleError(f"{where}: no such folder (write one with: formation-gcs plan MISSION --out {folder})")
    path = folder / BUNDLE_FILE
    if not path.is_file():
        raise PlanBundleError(f"{where}: {BUNDLE_FILE} is missing, so this is not a plan bundle "
                              f"(write one with: formation-gcs plan MISSION --out {folder})")
    try:
        data = json.loads(path.read_text())
        files, inputs, digest = data["files"], data["inputs"], data["digest"]
        fmt = data["format"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise PlanBundleError(f"{where}: {BUNDLE_FILE} cannot be read ({type(exc).__name__}: {exc})") from None
    if fmt != FORMAT:
        raise PlanBundleError(f"{where}: bundle format {fmt!r}, this formation-gcs reads format {FORMAT}")
    for rel, sha in files.items():
        p = folder / rel
        if not p.is_file():
            raise PlanBundleError(f"{where}: file {rel} is missing")
        if sha256_file(p) != sha:
            raise PlanBundleError(f"{where}: file {rel} changed since planning (SHA-256 {sha256_file(p)[:12]}, "
                                  f"planned {sha[:12]})")
    try:
        again = inputs_digest(inputs)
    except (KeyError, TypeError) as exc:
        raise PlanBundleError(f"{where}: {BUNDLE_FILE} inputs incomplete ({exc})") from None
    if again != digest:
        raise PlanBundleError(f"{where}: wrong digest: {BUNDLE_FILE} says {digest[:12]}, its inputs give {again[:12]}")
    for key in ("mission", "site"):
        entry = inputs.get(key)
        if entry and f"inputs/{key}-{entry['name']}" not in files:
            raise PlanBundleError(f"{where}: the copy of the {key} file ({entry['name']}) is not in the bundle")
    if "trajectories.npz" not in files:
        raise PlanBundleError(f"{where}: trajectories.npz is not in the bundle")
    return data


def load_bundle(folder: str | Path, *, replan: bool = False, callback=None) -> MissionPlan:
    """The plan of a bundle, checked (see the module's docstring); PlanBundleError when it cannot
    be flown.  ``replan``: plan afresh from the mission file where it is now instead."""
    folder = Path(folder)
    where = f"plan bundle {folder}"
    data = read_bundle(folder)
    inputs, digest = data["inputs"], data["digest"]
    mission_now = Path(inputs["mission"]["path"])
    if replan:
        if not mission_now.is_file():
            raise PlanBundleError(f"{where}: --replan needs the mission file {mission_now}, which is not there")
        mp = plan_file(mission_now, seed=inputs["planner"]["seed"], callback=callback,
                       source=f"replanned from {mission_now} (--replan; bundle {folder} not flown)")
        mp.provenance = replace(mp.provenance, bundle=str(folder), replaced=digest)
        return mp
    changed = []
    for key in ("mission", "site"):
        entry = inputs.get(key)
        if entry and Path(entry["path"]).is_file() and sha256_file(Path(entry["path"])) != entry["sha256"]:
            changed.append(f"the {key} file {entry['path']} changed since planning")
    if changed:
        raise PlanBundleError(f"{where}: " + "; ".join(changed) + " (plan it again, or --replan to plan afresh "
                                                                   "and fly that)")
    if inputs["version"] != project_version():
        raise PlanBundleError(f"{where}: planned with formation-gcs {inputs['version']}, this is "
                              f"{project_version()} (plan it again, or --replan)")
    copy = folder / "inputs" / f"mission-{inputs['mission']['name']}"
    site = folder / "inputs" / f"site-{inputs['site']['name']}" if inputs.get("site") else None
    mission = load_mission(copy, site_path=site)
    mp = plan_mission(mission, seed=inputs["planner"]["seed"], callback=callback)
    with np.load(folder / "trajectories.npz") as z:
        t, pos, vel, phase = z["t"], z["pos"], z["vel"], z["phase"]
    tr = mp.trajectories
    if t.shape != tr.t.shape or pos.shape != tr.pos.shape:
        raise PlanBundleError(f"{where}: planning its inputs here gives {tr.pos.shape[1]} samples of "
                              f"{tr.pos.shape[0]} UAVs, the bundle holds {pos.shape[1]} of {pos.shape[0]}: this "
                              f"planner is not the one that planned it (plan it again, or --replan)")
    diff = max(float(np.max(np.abs(t - tr.t))), float(np.max(np.abs(pos - tr.pos))),
               float(np.max(np.abs(vel - tr.vel))))
    if diff > SAME_TRAJECTORY_M or not np.array_equal(phase, tr.phase):
        raise PlanBundleError(f"{where}: planning its inputs here differs from the bundle's trajectories by "
                              f"{diff:.3g} m: this planner is not the one that planned it (plan it again, or --replan)")
    tr.t, tr.pos, tr.vel = t, pos, vel  # fly the bundle's own numbers
    mp.provenance = Provenance(digest=digest, source=f"plan bundle {folder}", inputs=inputs, bundle=str(folder))
    return mp
