"""``dvs bench domain`` end to end on a few starts, and its success rules on their own."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from dvs_core.bench.domain import (
    FAMILIES,
    MIN_OVERLAP,
    Row,
    Start,
    base_scenario,
    binned,
    draw_starts,
    main,
    success_common,
)
from dvs_core.sim.sweep import Outcome

pytestmark = pytest.mark.slow


def _start(translation_cm: float, rotation_deg: float) -> Start:
    return Start(
        0, "translation", (translation_cm, 0.0, 0.0), (0.0, 0.0, rotation_deg), translation_cm, 1.0, 1
    )


def _outcome(status: str, mm: float, deg: float) -> Outcome:
    return Outcome(0, "photometric", status, "", 10, mm, deg)


def test_the_two_success_rules() -> None:
    """Ours needs the verdict and 1 mm / 0.1°; the common rule reads the error alone: below 10 % of the
    start's in both parts, or below 1 cm and 1°."""
    start = _start(20.0, 10.0)  # 200 mm, 10°
    near = _outcome("budget", 5.0, 0.5)  # not converged, but within 1 cm and 1°
    assert not Row(start, "photometric", near).ours and Row(start, "photometric", near).common
    tenth = _outcome("failed", 19.0, 0.9)  # below 10 % of 200 mm and of 10°
    assert success_common(tenth, start) and not success_common(_outcome("failed", 21.0, 0.9), start)
    done = _outcome("converged", 0.5, 0.05)
    assert Row(start, "photometric", done).ours and Row(start, "photometric", done).common
    assert not success_common(_outcome("failed", np.nan, np.nan), start)


def test_starts_keep_the_overlap_and_cover_each_family() -> None:
    starts = draw_starts(base_scenario(), 4, seed=3)
    assert [s.family for s in starts] == [f for f in FAMILIES for _ in range(4)]
    assert all(s.overlap >= MIN_OVERLAP and s.draws >= 1 for s in starts)
    roll = [s for s in starts if s.family == "roll"]
    assert all(s.rotation_deg[:2] == (0.0, 0.0) and s.translation_cm == (0.0, 0.0, 0.0) for s in roll)
    rows = [Row(s, "m", _outcome("converged", 0.1, 0.01)) for s in starts]
    counts = binned(rows, "translation", "ours")["m"]
    assert sum(b for _, b in counts) == 4 and all(a == b for a, b in counts)  # only that family's starts


def test_bench_end_to_end(tmp_path, capsys) -> None:
    """One start per family, photometric VS only: the CSV holds every run, the PNG is written, the
    report gives the totals and a table per axis and rule."""
    assert main(["--per-family", "1", "--methods", "photometric", "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    with (tmp_path / "domain.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 and {r["family"] for r in rows} == set(FAMILIES)
    assert all(
        r["method"] == "photometric" and r["status"] in ("converged", "budget", "failed") for r in rows
    )
    assert (tmp_path / "domain.png").stat().st_size > 10_000
    assert "| method | starts | ours | common |" in out and out.count("success (ours) against") == 4
    assert main(["--methods", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown ['nope']" in capsys.readouterr().err
