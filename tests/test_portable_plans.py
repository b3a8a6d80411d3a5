"""A seed plans the same mission on any processor: the office machine that approves a plan and
the field laptop that checks its bundle again (gcs.plan.plan_bundle, to SAME_TRAJECTORY_M) must agree.

OpenBLAS picks its matrix kernels for the processor it runs on, and different kernels round
differently (the sample-major and path-major products once differed by 1.4e-14 m on an AMD EPYC
with OpenBLAS's own choice, and agreed under OPENBLAS_CORETYPE=Haswell).  The planner no
longer leaves any of its swarm's arithmetic to BLAS (planning.sampling_kernel), so two
processes made to use different BLAS kernels give the same samples bit for bit and the same
trajectories."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.plan.plan_bundle import SAME_TRAJECTORY_M

ROOT = Path(__file__).resolve().parents[1]

# A core type every processor of the architecture runs (the oldest OpenBLAS has a kernel for),
# so the forced process differs from one on the machine's own choice wherever that is newer.
GENERIC_CORE = {"x86_64": "Prescott", "AMD64": "Prescott", "aarch64": "ARMV8", "arm64": "ARMV8"}

PLAN_AND_DUMP = r"""
import sys
import numpy as np
from threadpoolctl import threadpool_info
from planning.mission_files import load_mission
from planning.planner import build_problem, plan_path
from planning.trajectory_build import build_trajectories
from planning.capture import capture_plan

mission = load_mission(sys.argv[1])
pr = build_problem(mission)
swarm = np.random.default_rng(3).uniform(pr.lower, pr.upper, (40, pr.lower.size))
plan = plan_path(mission, seed=11)
tr = build_trajectories(plan)
cp = capture_plan(tr, mission)
blas = [i.get("architecture") for i in threadpool_info() if i.get("internal_api") == "openblas"]
np.savez(sys.argv[2], samples=pr.layout.sample_path_major(swarm), sample_major=pr.layout.sample_major(swarm),
         cost=pr.cost(swarm), x=plan.x, pos=tr.pos, vel=tr.vel, t=tr.t, blas=np.array(blas),
         views=np.concatenate([s.views for s in cp.surfaces]), coverage=np.array([s.coverage for s in cp.surfaces]),
         shot_when=np.array([[s.uav, s.number, s.t] for s in cp.shots]),
         shot_aim=np.array([[s.yaw_deg, s.pitch_deg, s.standoff_m, s.gsd_mm] for s in cp.shots]))
"""


def _plan_in_subprocess(tmp_path: Path, tag: str, coretype: str | None) -> dict[str, np.ndarray]:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    if coretype is not None:
        env["OPENBLAS_CORETYPE"] = coretype
    out = tmp_path / f"{tag}.npz"
    proc = subprocess.run([sys.executable, "-c", PLAN_AND_DUMP, str(ROOT / "missions" / "bridge-three-gaps.yaml"),
                           str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"OPENBLAS_CORETYPE={coretype}: {proc.stderr[-2000:]}"
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def test_two_blas_kernels_plan_the_same_mission_the_same_way(tmp_path):
    generic = GENERIC_CORE.get(platform.machine())
    if generic is None:
        pytest.skip(f"no OpenBLAS core type known to run on every {platform.machine()} processor")
    own = _plan_in_subprocess(tmp_path, "own", None)
    forced = _plan_in_subprocess(tmp_path, "forced", generic)
    if list(own["blas"]) == list(forced["blas"]):
        # this processor's own choice is the generic kernel: force a second one that it also runs
        own = _plan_in_subprocess(tmp_path, "own", "Sandybridge" if generic == "Prescott" else "NEOVERSEN1")
    # the two processes did use different BLAS kernels (else the test proves nothing here)
    assert list(forced["blas"]) and list(own["blas"]) != list(forced["blas"]), (own["blas"], forced["blas"])
    # the swarm's samples and its J: bit for bit, in both layouts
    assert np.array_equal(own["samples"], forced["samples"])
    assert np.array_equal(own["sample_major"], forced["samples"].transpose(0, 2, 1))
    assert np.array_equal(own["cost"], forced["cost"])
    # the plan: the same decision vector, and trajectories within what a bundle check allows
    assert np.array_equal(own["x"], forced["x"])
    assert np.array_equal(own["t"], forced["t"])
    for key in ("pos", "vel"):
        diff = float(np.abs(own[key] - forced[key]).max())
        assert diff <= SAME_TRAJECTORY_M, (key, diff)
    # the pictures (planning.capture uses no BLAS): the same shots and the same coverage, cell by cell
    assert own["shot_when"].shape[0] > 40
    assert np.array_equal(own["shot_when"], forced["shot_when"])
    assert np.allclose(own["shot_aim"], forced["shot_aim"], rtol=0, atol=1e-6)
    assert np.array_equal(own["views"], forced["views"]) and np.array_equal(own["coverage"], forced["coverage"])
