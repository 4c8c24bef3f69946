"""Every script in examples/ runs as a user would run it (``--quick``: 320×240), and says what it did."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = sorted(p for p in EXAMPLES.glob("[0-9]*.py"))


def test_examples_folder_is_complete():
    assert len(SCRIPTS) >= 5, SCRIPTS


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_example_runs(script: Path, tmp_path: Path):
    out = subprocess.run(
        [sys.executable, str(script), "--quick"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=1200,  # a hang guard (as pyproject's): example 06 takes about 40 s idle
    )
    assert out.returncode == 0, out.stderr[-2000:]
    text = out.stdout
    if script.stem.startswith("02"):
        median = float(re.search(r"median ([0-9.]+) px", text).group(1))
        assert "ok=True" in text and median < 0.1, text
    elif script.stem.startswith("06"):  # a batch across a killed server: every run is accounted for
        assert re.search(r"after the restart: (\d+) of \1 runs listed \(none lost\)", text), text
    else:
        assert "converged" in text or "100%" in text, text
    if script.stem.startswith("01"):
        assert (tmp_path / "fig2.png").stat().st_size > 10_000
