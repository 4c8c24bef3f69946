"""Side-by-side comparisons (dvs_core.sim.compare): same start, one setting different, one figure, one CSV."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim.compare import ComparisonSpec, Variant, run_comparison

SMALL = {**small_images(275.0, 260.0), "stop.max_steps": 12}  # the plane's K̂ (550/520) halved


def spec(*variants: tuple[str, dict]) -> ComparisonSpec:
    return ComparisonSpec(variants=[Variant(name=n, overrides=o) for n, o in variants])


@pytest.mark.slow
def test_two_variants_share_the_start_and_differ_in_the_setting(tmp_path):
    base = load_scenario("plane").with_overrides(SMALL)
    cmp = run_comparison(base, spec(("K̂ +10 %", {}), ("K̂ +80 %", {"assumed.au": 450.0, "assumed.av": 450.0})))
    a, b = cmp.results
    assert [r.scenario["assumed"]["au"] for r in cmp.results] == [275.0, 450.0]
    assert a.steps == b.steps == 12
    # the same start pose, then different paths: K̂ changes ε (12) and so the commanded twist
    np.testing.assert_allclose(a.arrays["t_err"][0], b.arrays["t_err"][0], atol=1e-12)
    assert np.linalg.norm(a.arrays["t_err"][-1] - b.arrays["t_err"][-1]) > 1e-3  # > 1 mm apart
    for r in cmp.results:  # both move towards the goal
        assert r.arrays["t_err_norm"][-1] < r.arrays["t_err_norm"][0] - 0.01  # by more than 1 cm
    assert cmp.differs == ["assumed.au", "assumed.av"]

    rows = list(csv.reader(io.StringIO(cmp.csv_text())))
    assert rows[0][:3] == ["variant", "k", "t"] and len(rows) == 1 + 24
    assert [r[0] for r in rows[1:]] == ["K̂ +10 %"] * 12 + ["K̂ +80 %"] * 12
    assert rows[13][1] == "0" and rows[-1][1] == "11"

    fig = cmp.figure(tmp_path / "cmp.png")
    legends = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert legends.count("K̂ +10 %") >= 4 and legends.count("K̂ +80 %") >= 4  # trajectories and curves
    assert "assumed.au" in fig._suptitle.get_text()
    assert (tmp_path / "cmp.png").stat().st_size > 20_000


@pytest.mark.parametrize(
    ("variants", "message"),
    [
        ([("only", {})], "at least 2"),
        ([(f"v{i}", {}) for i in range(5)], "at most 4"),
        ([("same", {}), ("same", {"control.lam": 5})], "names must differ"),
        ([("a", {}), ("b", {"initial.rotation_deg": [0, 0, 10]})], "same pose"),
    ],
)
def test_bad_specs_are_rejected(variants, message):
    with pytest.raises(ValueError, match=message):
        spec(*variants)


def test_a_bad_override_names_its_variant():
    base = load_scenario("plane")
    with pytest.raises(ValueError, match=r"(?s)variant 'b'.*control.lam"):
        spec(("a", {}), ("b", {"control.lam": -1})).scenarios(base)
    with pytest.raises(ValueError, match=r"(?s)variant 'a'.*no.such"):
        spec(("a", {"no.such": 1}), ("b", {})).scenarios(base)


@pytest.mark.slow
def test_dvs_compare_runs_a_lessons_comparison(tmp_path, capsys):
    from dvs_core.cli.compare import main

    assert main(["nope"]) == 2 and "unknown lesson" in capsys.readouterr().err
    assert main(["01-fig2"]) == 2 and "no comparison step" in capsys.readouterr().err
    sets = [a for k, v in {**SMALL, "stop.max_steps": 4}.items() for a in ("--set", f"{k}={v}")]
    assert main(["04-path-planning", *sets, "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("planned (24)/(26)") and lines[1].startswith("proportional (20)")
    assert all(" 4 steps" in line for line in lines[:2])
    rows = (tmp_path / "comparison.csv").read_text().splitlines()
    assert len(rows) == 1 + 8 and (tmp_path / "comparison.png").stat().st_size > 20_000
