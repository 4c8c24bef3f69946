"""``dvs bench own-runs`` runs end to end: students' pages take own runs and start them, the figures
for each count are filled in, every own run steps beside the presenter's.  The rates themselves are
the benchmark's to report (docs/benchmarks.md), not this test's."""

from __future__ import annotations

import json
import math

import pytest
from test_cli import dvs

from app import own_runs_bench


def test_the_own_runs_bench_reports_each_count_of_own_runs(capsys, small):
    sets = [a for k, v in small.items() for a in ("--set", f"{k}={v}")]
    quick = ["--n", "2", "--seconds", "3", "--rounds", "1", "--scenario", "plane"]
    assert own_runs_bench.main([*quick, *sets]) == 0
    out = capsys.readouterr().out
    assert "shared core(s)" in out
    figures = json.loads(out[out.index("{") :])
    assert sorted(figures, key=int) == ["0", "1", "2"]
    assert math.isnan(figures["0"]["own_median"]) and figures["0"]["kB_per_s_per_page"] == 0
    for n in ("1", "2"):
        f = figures[n]
        assert f["steps_per_s"] > 0 and f["vs_0"] > 0  # the presenter's run goes on
        assert f["own_lowest"] > 0  # and every own run steps
        assert f["kB_per_s_per_page"] > 1  # each own run's page is sent its own view
        assert f["rss_MB_per_own_run"] > 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--n", "0"], "argument --n: must be 1-64, got 0"),
        (["--seconds", "-1"], "argument --seconds:"),
        (["--scenario", "nope"], "unknown scenario 'nope'"),
    ],
)
def test_bad_options_are_one_line_and_exit_2(args, message):
    proc = dvs("bench", "own-runs", *args)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
