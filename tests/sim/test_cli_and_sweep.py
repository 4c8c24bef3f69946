"""`dvs run` and `dvs sweep` end to end (real runs, kept short)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim.sweep import VARIANTS, format_table, report, run_sweep

SMALL = [f"{k}={v}" for k, v in small_images(275.0, 260.0).items()]  # the plane's K̂ (550/520) halved


def test_dvs_run_writes_a_run_folder(tmp_path):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "app.cli", "run", "plane", "--quiet", "--out", str(out)]
    for s in [*SMALL, "stop.max_steps=25"]:
        args += ["--set", s]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr  # 25 steps: out of budget, not converged
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "budget" and summary["steps"] == 25
    assert summary["final_translation_mm"] < summary["initial_translation_mm"]
    assert (out / "figure.png").stat().st_size > 10_000
    assert "run folder" in proc.stdout


def test_dvs_run_rejects_a_bad_override():
    proc = subprocess.run(
        [sys.executable, "-m", "app.cli", "run", "plane", "--set", "control.lam=-1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "lam" in proc.stderr


def test_dvs_sweep_random_starts_reports_success_by_start(tmp_path):
    args = [sys.executable, "-m", "app.cli", "sweep", "paper-fig2-saddle", "--random-starts", "--n", "2"]
    args += ["--workers", "1", "--seeds", "2", "--out", str(tmp_path)]
    for s in [*SMALL, "stop.max_steps=3"]:
        args += ["--set", s]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    table = (tmp_path / "table.md").read_text()
    assert "success by start:" in table and "2 × budget: step budget of # steps reached" in table
    # each measure's bins hold the two runs, none a success in 3 steps
    for measure in ("focal", "distance", "angle"):
        rows = [r.split("|") for r in table.splitlines() if r.startswith(f"| {measure}")]
        assert len(rows) == 3 and sum(int(r[3]) for r in rows) == 2, table
    assert "| 0% (0) |" in table and "100%" not in table


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        yield cluster


def test_sweep_on_a_local_dask_cluster(dask_cluster):
    base = load_scenario("plane").with_overrides([*SMALL, "stop.max_steps=40"])
    done: list[str] = []  # the progress bar's feed (dvs sweep --progress, dvs bench domain --dask)
    outcomes = run_sweep(
        base,
        1,
        seed=3,
        dask_address=dask_cluster.scheduler_address,
        variants=["nonmetric", "plane"],
        focal_error=0.1,
        pp_error=0.01,
        progress=lambda o: done.append(o.variant),
    )
    assert [o.variant for o in outcomes] == ["nonmetric", "plane"]  # in job order
    assert sorted(done) == ["nonmetric", "plane"]  # each reported as it finished
    assert all(o.status in ("converged", "budget") for o in outcomes), outcomes
    # each variant turned the camera towards the goal from the same sampled start (16.3° away)
    start_deg = float(np.linalg.norm(base.initial.rotation_deg))
    assert all(o.rotation_deg < 0.9 * start_deg for o in outcomes), outcomes
    table = report(outcomes)
    assert set(table) == {"nonmetric", "plane"} and all(r["runs"] == 1 for r in table.values())
    assert "| nonmetric | 1 |" in format_table(table)
    assert set(VARIANTS) >= set(table)


def test_sweep_samples_keep_the_object_in_view():
    from dvs_core.sim.sweep import object_in_view, sample_overrides

    base = load_scenario("paper-fig2-saddle")
    assert object_in_view(base, np.array(base.initial.translation_cm), np.array(base.initial.rotation_deg))
    assert not object_in_view(base, np.zeros(3), np.array([0.0, 45.0, 0.0]))  # turned away
    rng = np.random.default_rng(1)
    for _ in range(5):
        ov = sample_overrides(base, rng, focal_error=0.5, pp_error=0.05)
        t, r = np.array(ov["initial.translation_cm"]), np.array(ov["initial.rotation_deg"])
        assert np.linalg.norm(t) == pytest.approx(66.2, abs=0.05) and np.linalg.norm(r) == pytest.approx(
            33.7, abs=0.05
        )
        assert object_in_view(base, t, r) and 250 <= ov["assumed.au"] <= 750


def test_random_starts_cover_the_stated_ranges_and_the_report_names_failures():
    from dvs_core.sim.sweep import (
        START_BINS,
        Outcome,
        failure_reasons,
        format_by_start,
        format_worst,
        loop_actions,
        object_in_view,
        sample_random_start,
        success_by_start,
        worst_cases,
    )

    base = load_scenario("paper-fig2-saddle").with_overrides(SMALL)
    rng = np.random.default_rng(2)
    starts = [sample_random_start(base, rng, seeds=4) for _ in range(40)]
    t = np.array([np.linalg.norm(s["initial.translation_cm"]) for s in starts])
    r = np.array([np.linalg.norm(s["initial.rotation_deg"]) for s in starts])
    f = np.array([[s["assumed.au"], s["assumed.av"]] for s in starts]) / 250.0
    pp = np.array([[s["assumed.u0"] - 159.5, s["assumed.v0"] - 119.5] for s in starts])
    assert 30 <= t.min() and t.max() <= 70 and t.max() - t.min() > 20
    assert 15 <= r.min() and r.max() <= 40 and r.max() - r.min() > 10
    assert 0.5 <= f.min() and f.max() <= 1.8 and np.abs(pp).max() <= 20.0  # ±40 px of 640, at 320 px
    assert {s["world.seed"] for s in starts} == {0, 1, 2, 3}
    for s in starts:
        t_cm, r_deg = np.array(s["initial.translation_cm"]), np.array(s["initial.rotation_deg"])
        assert object_in_view(base, t_cm, r_deg)
    outcomes = [
        Outcome(0, "v", "converged", "ok", 300, 0.2, 0.01, starts[0]),
        Outcome(1, "v", "failed", "registration failed: unexplained: median 12 grey", 91, 350, 21, starts[1]),
        Outcome(2, "v", "failed", "registration failed: unexplained: median 8.1 grey", 60, 40, 3, starts[2]),
        Outcome(3, "v", "budget", "step budget of 600 steps reached", 600, 1.1, 0.05, starts[3]),
    ]
    outcomes[0].notes[:] = ["step 180: ... gains ×1.62 (control/rate.py)", "step 290: ... widened to ..."]
    outcomes[3].notes.append("step 200: ... gains ×1.10 (control/rate.py)")
    assert loop_actions(outcomes) == {"gain boost": 2, "widened (30)": 1}
    assert failure_reasons(outcomes) == {
        "failed: registration failed: unexplained: median # grey": 2,
        "budget: step budget of # steps reached": 1,
    }
    worst = worst_cases(outcomes, 2)
    assert [o.sample for o in worst] == [1, 2] and "| 1 | failed | 91 | 350.000 |" in format_worst(worst)
    rows = success_by_start(outcomes, (250.0, 250.0))
    for key in START_BINS:  # every run in one bin of each measure, the one success counted once
        assert (
            sum(n for k, _, n, _ in rows if k == key) == 4
            and sum(ok for k, _, _, ok in rows if k == key) == 1
        )
    lone = {**starts[0], "assumed.au": 0.6 * 250, "assumed.av": 1.1 * 250}  # the axis furthest from ×1
    lone |= {"initial.translation_cm": [0.0, 0.0, -50.0], "initial.rotation_deg": [0.0, 35.0, 0.0]}
    rows = success_by_start([Outcome(0, "v", "converged", "ok", 300, 0.2, 0.01, lone)], (250.0, 250.0))
    assert [(k.split()[0], b) for k, b, n, _ in rows if n] == [
        ("focal", "< 0.8"),
        ("distance", "0.45–0.6"),
        ("angle", "≥ 32"),
    ]
    assert "| 100% (1) |" in format_by_start(rows)

