"""The README's library example runs as written."""

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_pieces_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    (code,) = [b for b in blocks if "DirectEstimator(" in b]
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    reg, out = scope["reg"], scope["out"]
    assert reg.ok and reg.rms < 10.0, reg.failure
    assert out.twist.shape == (6,) and abs(out.twist).sum() > 0
    assert "True" in capsys.readouterr().out
