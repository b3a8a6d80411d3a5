"""A rehearsal campaign's figures (gcs/rehearsal/campaign.py): the failure rate's one-sided 95 %
Clopper-Pearson upper bound, and the worst runs by true separation and clearance."""

from __future__ import annotations

import pytest
from scipy.stats import binom

from gcs.rehearsal.campaign import failure_bound, worst_runs


@pytest.mark.parametrize("failures,runs", [(0, 1), (0, 300), (0, 3000), (1, 20), (2, 10), (7, 300)])
def test_the_bound_is_the_rate_that_would_give_so_few_failures_one_time_in_twenty(failures, runs):
    p = failure_bound(failures, runs)
    # at the bound, `failures` or fewer of `runs` come with probability 5 %, the definition
    assert binom.cdf(failures, runs, p) == pytest.approx(0.05, abs=1e-9)
    assert failures / runs < p < 1.0


def test_no_failure_in_300_runs_bounds_the_rate_below_one_in_a_hundred():
    # the rule of three: 300 clean runs for "fewer than 1 in 100", 3000 for 1 in 1000
    assert failure_bound(0, 300) == pytest.approx(1 - 0.05 ** (1 / 300)) and failure_bound(0, 300) < 0.01
    assert failure_bound(0, 3000) < 0.001 < failure_bound(0, 2900)
    assert failure_bound(4, 4) == 1.0 and failure_bound(0, 0) is None
    with pytest.raises(ValueError, match="failures must be within 0..runs"):
        failure_bound(5, 4)


def test_the_worst_runs_come_smallest_first_with_their_replays():
    recs = [{"run": k, "outcome": "completed", "abort_rule": None, "replay": f"run {k}", "replay_tui": f"tui {k}",
             "truth": {"min_separation_m": sep, "min_clearance_m": clear}}
            for k, sep, clear in ((1, 3.2, 1.5), (2, 1.4, 2.0), (3, 2.8, 0.9), (4, 1.4, 1.1))]
    recs.append({"run": 5, "outcome": "error", "replay": "run 5", "truth": None})  # no truth: not ranked
    by_sep = worst_runs(recs, "min_separation_m")
    assert [w["run"] for w in by_sep] == [2, 4, 3]  # ties by run number
    assert by_sep[0] == {"run": 2, "min_separation_m": 1.4, "outcome": "completed", "abort_rule": None,
                         "replay": "run 2", "replay_tui": "tui 2"}
    assert [w["run"] for w in worst_runs(recs, "min_clearance_m", n=2)] == [3, 4]
