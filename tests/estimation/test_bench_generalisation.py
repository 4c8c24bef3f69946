"""``dvs bench generalisation`` on a few pairs: every section printed, the verdicts hold."""

from __future__ import annotations

import re

from dvs_core.bench import generalisation


def test_two_pairs_print_the_confusion_matrix_errors_silent_failures_and_ecc(capsys):
    argv = ["--pairs", "1", "--kind", "plane", "--kind", "sphere_cap", "--seed", "3"]
    assert generalisation.main(argv) == 0
    out = capsys.readouterr().out
    assert "cores" in out.splitlines()[0]
    lines = out.splitlines()
    rows = {ln.split()[0]: ln.split() for ln in lines if ln.startswith(("plane ", "sphere_cap "))}
    assert set(rows) == {"plane", "sphere_cap"}
    assert int(rows["plane"][1]) == 1 and int(rows["plane"][3]) == 0  # one pair, none ok but wrong
    assert re.search(r"^group +pairs +ok +ok>1px +rej<=1px +median +p90", out, re.M)
    assert re.search(r"^truth +planar +parallax +not ok", out, re.M)
    assert re.search(r"ok but wrong \(ok=True, error > 1.0 px\): 0 of 2", out)
    assert "ESM vs ECC" in out and re.search(r"^ECC +\d+%", out, re.M)


def test_a_pair_reruns_alone_and_saved_outcomes_print_the_same_tables(tmp_path, capsys):
    """``--pair`` re-runs one pair of a run from its own seed; ``--report`` prints the tables of ``--out``."""
    path = tmp_path / "pairs.jsonl"
    argv = ["--pairs", "2", "--kind", "plane", "--seed", "5", "--no-ecc", "--out", str(path)]
    assert generalisation.main(argv) == 0
    first = capsys.readouterr().out
    assert generalisation.main(["--seed", "5", "--no-ecc", "--pair", "plane:1"]) == 0
    again = capsys.readouterr().out
    saved = generalisation.load([str(path)])
    assert len(saved) == 2
    assert f"error {saved[1].error:.3f} px" in again  # the same pair, the same result
    assert generalisation.main(["--report", str(path)]) == 0
    table = capsys.readouterr().out
    assert table.splitlines()[0] == first.splitlines()[1]  # "2 pairs; ..."
    assert [ln for ln in table.splitlines() if ln.startswith("plane ")] == [
        ln for ln in first.splitlines() if ln.startswith("plane ")
    ]
