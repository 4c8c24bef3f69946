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
    assert int(rows["plane"][1]) == 1 and int(rows["plane"][-2]) == 0  # one pair, none ok but wrong
    assert re.search(r"^truth +planar +parallax +not ok", out, re.M)
    assert re.search(r"ok but wrong \(ok=True, error > 1.0 px\): 0 of 2", out)
    assert "ESM vs ECC" in out and re.search(r"^ECC +\d+%", out, re.M)
