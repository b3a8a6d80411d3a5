"""Approved plans: the bundle ``plan --out`` writes, and every way ``--plan DIR`` refuses one that
is not what was reviewed (issue 12).  Real files, the real CLI; nothing flies here (see
test_rehearsal.py for the flights)."""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.plan.plan_bundle import PlanBundleError, inputs_digest, load_bundle, plan_file, project_version, read_bundle

from .cli_in_process import cli

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "gcs.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


@pytest.fixture()
def site_copy(tmp_path):
    """The rotation mission and its site, copied where a test may edit them."""
    d = tmp_path / "missions"
    d.mkdir()
    for name in ("bridge-rotation.yaml", "light-rail-bridge.site.yaml"):
        shutil.copy(ROOT / "missions" / name, d / name)
    return d


@pytest.fixture()
def bundle(tmp_path, site_copy):
    out = tmp_path / "P"
    p = _cli("plan", site_copy / "bridge-rotation.yaml", "--out", out, "--no-plots")
    assert p.returncode == 0, p.stderr
    return out, p.stdout


@pytest.fixture(scope="module")
def planned_once(tmp_path_factory):
    """One bundle of the rotation mission, planned once for the tests that damage a copy of it
    and leave its mission and site files alone (planning takes ~12 s a time on CI's machine)."""
    base = tmp_path_factory.mktemp("bundle")
    d = base / "missions"
    d.mkdir()
    for name in ("bridge-rotation.yaml", "light-rail-bridge.site.yaml"):
        shutil.copy(ROOT / "missions" / name, d / name)
    p = _cli("plan", d / "bridge-rotation.yaml", "--out", base / "P", "--no-plots")
    assert p.returncode == 0, p.stderr
    return base / "P", p.stdout


@pytest.fixture()
def bundle_copy(tmp_path, planned_once):
    """A copy of :func:`planned_once`'s bundle, this test's to damage."""
    out = tmp_path / "P"
    shutil.copytree(planned_once[0], out)
    return out, planned_once[1]


def test_plan_writes_a_bundle_whose_digest_is_its_inputs(bundle, site_copy):
    out, stdout = bundle
    data = json.loads((out / "bundle.json").read_text())
    assert f"plan digest {data['digest']}" in stdout
    # the digest is of the inputs: planning the same files again (elsewhere) gives the same digest
    again = plan_file(site_copy / "bridge-rotation.yaml")
    assert again.provenance.digest == data["digest"]
    assert data["inputs"]["planner"]["seed"] == 1 and data["inputs"]["site"]["name"] == "light-rail-bridge.site.yaml"
    assert (out / "inputs" / "mission-bridge-rotation.yaml").read_bytes() == (site_copy / "bridge-rotation.yaml").read_bytes()
    t = data["plan"]["transitions"][0]
    assert (t["shape"], round(t["t1"]), round(t["t4"])) == ("rotation", 20, 35)
    assert data["plan"]["checked_against"]["constraints"]["max_speed"] == 5.0
    # flying it: the bundle's own trajectories, with its provenance
    mp = load_bundle(out)
    with np.load(out / "trajectories.npz") as z:
        assert np.array_equal(mp.trajectories.pos, z["pos"])
    assert mp.provenance.digest == data["digest"] and mp.provenance.source == f"plan bundle {out}"
    assert mp.feasible


def test_a_changed_mission_or_site_file_is_refused_by_name(bundle, site_copy):
    out, _ = bundle
    mission = site_copy / "bridge-rotation.yaml"
    mission.write_text(mission.read_text().replace("ground_speed: 3.0", "ground_speed: 3.5"))
    p = _cli("run", "--plan", out, "--sim")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert f"the mission file {mission.resolve()} changed since planning" in p.stderr
    assert "--replan" in p.stderr
    site = site_copy / "light-rail-bridge.site.yaml"
    mission.write_bytes((out / "inputs" / "mission-bridge-rotation.yaml").read_bytes())  # mission back as planned
    site.write_text(site.read_text() + "\n# surveyed again\n")
    with pytest.raises(PlanBundleError, match=r"the site file .*light-rail-bridge.site.yaml changed since planning"):
        load_bundle(out)


def test_replan_plans_afresh_and_says_so(bundle, site_copy):
    out, _ = bundle
    old = json.loads((out / "bundle.json").read_text())["digest"]
    mission = site_copy / "bridge-rotation.yaml"
    mission.write_text(mission.read_text().replace("ground_speed: 3.0", "ground_speed: 2.5"))
    mp = load_bundle(out, replan=True)
    assert mp.provenance.replaced == old and mp.provenance.digest != old
    assert "--replan" in mp.provenance.source
    assert mp.trajectories.duration_s > 65  # the slower mission, not the bundle's


def test_a_moved_bundle_flies_its_own_copies(bundle, site_copy, tmp_path):
    out, _ = bundle
    shutil.rmtree(site_copy)  # the field laptop has only the bundle
    assert load_bundle(out).feasible


@pytest.mark.parametrize("damage, says", [
    (lambda d: (d / "trajectories.npz").unlink(), "file trajectories.npz is missing"),
    (lambda d: (d / "bundle.json").unlink(), "bundle.json is missing, so this is not a plan bundle"),
    (lambda d: (d / "trajectories" / "uav-2.csv").write_text("t,x\n0,0\n"), "file trajectories/uav-2.csv changed since planning"),
    (lambda d: (d / "bundle.json").write_text((d / "bundle.json").read_text().replace('"seed": 1', '"seed": 2')),
     "wrong digest"),
    (lambda d: (d / "bundle.json").write_text("{not json"), "bundle.json cannot be read"),
])
def test_a_damaged_bundle_is_one_line_exit_2(bundle_copy, damage, says):
    out, _ = bundle_copy
    damage(out)
    p = _cli("run", "--plan", out, "--sim")
    assert p.returncode == 2, p.stderr
    assert says in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def _rewrite(out: Path, change) -> None:
    """Edit bundle.json's data with ``change`` and give it the digest its inputs then have (what
    another formation-gcs, or a careless hand, would have written)."""
    data = json.loads((out / "bundle.json").read_text())
    change(data)
    with contextlib.suppress(KeyError, TypeError):
        data["digest"] = inputs_digest(data["inputs"])
    (out / "bundle.json").write_text(json.dumps(data))


def _drop_mission_copy(data: dict) -> None:
    name = data["inputs"]["mission"]["name"]
    del data["files"][f"inputs/mission-{name}"]


@pytest.mark.parametrize("change, replan, says", [
    (lambda d: d.update(format=99), False, "bundle format 99, this formation-gcs reads format"),
    (lambda d: d["inputs"].pop("planner"), False, "bundle.json inputs incomplete ('planner')"),
    (_drop_mission_copy, False, "the copy of the mission file (bridge-rotation.yaml) is not in the bundle"),
    (lambda d: d["inputs"].update(version="0.0.1"), False,
     f"planned with formation-gcs 0.0.1, this is {project_version()} (plan it again, or --replan)"),
    (lambda d: d["inputs"]["mission"].update(path="/nonexistent/bridge-rotation.yaml"), True,
     "--replan needs the mission file /nonexistent/bridge-rotation.yaml, which is not there"),
], ids=["format", "inputs-incomplete", "no-mission-copy", "another-version", "replan-mission-gone"])
def test_a_bundle_that_is_not_this_gcss_to_fly_is_one_line_exit_2(bundle_copy, change, replan, says):
    """The bundle refusals the README lists, each through the CLI: exit 2, the one line naming
    what to do, nothing started (no fleet: the refusal comes before it)."""
    out, _ = bundle_copy
    _rewrite(out, change)
    p = _cli("run", "--plan", out, "--sim", *(["--replan"] if replan else []))
    assert p.returncode == 2, p.stderr
    assert says in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert "preflight" not in p.stdout.lower() and "simulated vehicle" not in p.stdout.lower(), p.stdout


def test_a_bundle_from_another_planner_is_refused(bundle_copy):
    out, _ = bundle_copy
    data = read_bundle(out)
    with np.load(out / "trajectories.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["pos"] = arrays["pos"] + 0.01  # what a different planner version would have produced
    np.savez(out / "trajectories.npz", **arrays)
    from gcs.plan.plan_bundle import sha256_file

    data["files"]["trajectories.npz"] = sha256_file(out / "trajectories.npz")
    (out / "bundle.json").write_text(json.dumps(data))
    with pytest.raises(PlanBundleError, match="differs from the bundle's trajectories by 0.01 m"):
        load_bundle(out)


def test_plan_arguments_are_checked(bundle_copy):
    out, _ = bundle_copy
    cases = ((["run", "missions/bridge-rotation.yaml", "--plan", out, "--sim"], "one of the two"),
             (["run", "--sim"], "one of the two"),
             (["run", "--plan", out, "--sim", "--seed", "3"], "the bundle was planned with its own seed"),
             (["run", "missions/bridge-rotation.yaml", "--sim", "--replan"], "--replan goes with --plan"),
             (["run", "--plan", out / "nothing", "--sim"], "no such folder"))
    for k, (args, says) in enumerate(cases):
        p = (_cli if k == 0 else cli)(*args)  # the first in a process of its own, the others in this one
        assert p.returncode == 2 and says in p.stderr and "Traceback" not in p.stderr, (args, p.stderr)
