"""``dvs bench viewers`` runs end to end: real viewer clients read what the server sends, the figures
for each count are filled in, a late joiner gets the whole current state.  The rates themselves are
the benchmark's to report (docs/benchmarks.md), not this test's."""

from __future__ import annotations

import json
import math

import pytest
from test_cli import dvs

from app import viewers_bench


def test_the_viewers_bench_reports_each_count_of_viewers(capsys, small):
    sets = [a for k, v in small.items() for a in ("--set", f"{k}={v}")]
    quick = ["--n", "3", "--seconds", "2", "--rounds", "1", "--scenario", "plane"]
    assert viewers_bench.main([*quick, *sets]) == 0
    out = capsys.readouterr().out
    assert "goal: 3 viewers keep ≥ 85% of the 0-viewer loop rate:" in out
    figures = json.loads(out[out.index("{") :])
    assert sorted(figures, key=int) == ["0", "1", "3"]
    assert figures["0"]["kB_per_s_per_viewer"] == 0 and math.isnan(figures["0"]["join_ms"])
    for n in ("1", "3"):
        f = figures[n]
        assert f["steps_per_s"] > 0 and f["vs_0"] > 0
        assert f["kB_per_s_per_viewer"] > 1  # the panels and the status reach every viewer while playing
        assert f["join_ms"] > 0 and f["join_kB"] > 100  # the replay holds the scene's meshes and images


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--n", "0"], "argument --n: must be 1-200, got 0"),
        (["--seconds", "-1"], "argument --seconds:"),
        (["--scenario", "nope"], "unknown scenario 'nope'"),
    ],
)
def test_bad_options_are_one_line_and_exit_2(args, message):
    proc = dvs("bench", "viewers", *args)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
