"""The data-flow boundary of docs/design.md §1: the method never imports the world (ground truth), and
association/ stands alone."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "dvs_core"


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against the package
                pkg = path.relative_to(ROOT.parent).with_suffix("").parts[: -node.level]
                base = ".".join([*pkg, base]) if base else ".".join(pkg)
            out.add(base)
    return out


@pytest.mark.parametrize("package", ["estimation", "control"])
def test_method_never_imports_the_world(package):
    files = sorted((ROOT / package).glob("*.py"))
    assert files
    for f in files:
        bad = {m for m in imported_modules(f) if m.startswith(("dvs_core.world", "dvs_core.sim"))}
        assert not bad, f"{f.name} imports {bad}: the estimator/controller must see only images and K̂"


def test_association_is_the_library_of_the_second_paper_alone():
    """association/ (Blanco et al.: gating, NN, JCBB, the SLAM benchmark) imports no other part of
    dvs_core: the feature-based estimator that uses it lives in estimation/."""
    files = sorted((ROOT / "association").glob("*.py"))
    assert files
    for f in files:
        bad = {
            m
            for m in imported_modules(f)
            if m.startswith("dvs_core") and not m.startswith("dvs_core.association")
        }
        assert not bad, f"{f.name} imports {bad}: association/ is the second paper's library alone"


def test_the_library_never_imports_the_demonstrator():
    """dvs_core (its command line included) stands alone; app/ builds on it, never the reverse."""
    files = sorted(ROOT.rglob("*.py"))
    assert ROOT / "cli" / "__init__.py" in files
    for f in files:
        bad = {m for m in imported_modules(f) if m == "app" or m.startswith("app.")}
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"
