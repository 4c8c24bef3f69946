"""The package as a user installs it: the wheel carries every package and the shipped assets, runs
outside the repository, and every third-party import is a declared dependency."""

from __future__ import annotations

import ast
import functools
import importlib.metadata as md
import re
import signal
import subprocess
import sys
import sysconfig
import time
import tomllib
from pathlib import Path

import httpx
import pytest
from setuptools import find_packages

from app.serve import free_port
from dvs_core.scenarios import small_images

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
OWN = {"app", "dvs_core"}


def _name(requirement: str) -> str:
    """The normalised distribution name of a PEP 508 requirement ("scipy>=1.11; ..." → "scipy")."""
    match = re.match(r"[A-Za-z0-9._-]+", requirement)
    assert match, requirement
    return re.sub(r"[-_.]+", "-", match.group(0)).lower()


@functools.cache
def _providers() -> dict[str, list[str]]:
    return md.packages_distributions()  # reads every installed distribution's file list: slow


def _distributions(module: str) -> set[str]:
    """The installed distributions that provide top-level ``module`` (normalised names)."""
    return {_name(d) for d in _providers().get(module, [])}


def _third_party_imports() -> dict[str, dict[str, bool]]:
    """top-level module → {file: imported at module level} over dvs_core and app (absolute imports)."""
    found: dict[str, dict[str, bool]] = {}
    for path in sorted([*(ROOT / "dvs_core").rglob("*.py"), *(ROOT / "app").rglob("*.py")]):
        tree = ast.parse(path.read_text())
        top = {id(node) for node in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                module = name.split(".")[0]
                if module in sys.stdlib_module_names or module in OWN or module == "__future__":
                    continue
                where = found.setdefault(module, {})
                rel = str(path.relative_to(ROOT))
                where[rel] = where.get(rel, False) or id(node) in top
    return found


def test_the_package_list_names_every_package_of_the_tree():
    """pyproject lists the packages by hand (assets/ is mapped into dvs_core): none may be missing."""
    tool = PYPROJECT["tool"]["setuptools"]
    assets = {f"dvs_core.assets.{p}" for p in find_packages(str(ROOT / "assets"))}
    assets |= {f"dvs_core.assets.{d.name}" for d in (ROOT / "assets").iterdir() if d.is_dir()}
    tree = set(find_packages(str(ROOT), include=["dvs_core*", "app*"])) | {"dvs_core.assets"} | assets
    assert set(tool["packages"]) == tree
    assert tool["package-dir"] == {"dvs_core.assets": "assets"}


def test_every_third_party_import_is_a_declared_dependency():
    """A module-level import needs a runtime dependency (a plain install must import every module); an
    import inside a function may come from an extra (dask for ``dvs sweep --dask``)."""
    project = PYPROJECT["project"]
    runtime = {_name(r) for r in project["dependencies"]}
    extras = {_name(r) for reqs in project["optional-dependencies"].values() for r in reqs}
    imports = _third_party_imports()
    assert {"numpy", "cv2", "viser", "fastapi", "uvicorn", "trimesh"} <= set(imports)  # the scan works
    for module, files in imports.items():
        dists = _distributions(module)
        assert dists, f"{module} (imported in {sorted(files)}) is not installed"
        at_import = sorted(f for f, top in files.items() if top)
        if at_import:
            assert dists & runtime, f"{module} ({dists}) is imported at module level in {at_import}"
        else:
            assert dists & (runtime | extras), f"{module} ({dists}) is not declared"
    unused = runtime - {d for m in imports for d in _distributions(m)}
    assert unused == {"fastapi-offline"}  # read with importlib.resources (app/docs_offline.py), not imported


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with the wheel of this checkout installed (not editable): its ``bin`` folder.

    The wheel goes in without its dependencies, which the venv reads from this test's own
    environment through a path file: a path listed there is put on sys.path but its own path files
    are not read, so this checkout's editable install stays out, and the dependencies need no second
    download (that they are all declared is the test above)."""
    tmp = tmp_path_factory.mktemp("wheel")
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(tmp), str(ROOT)]
    subprocess.run(build, check=True, timeout=600)
    (wheel,) = tmp.glob("dvs-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    python = str(venv / "bin" / "python")
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    Path(site, "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    pip = [python, "-m", "pip", "install", "--quiet", "--no-deps", "--disable-pip-version-check"]
    subprocess.run([*pip, str(wheel)], check=True, timeout=600)
    return venv / "bin"


SMALL = [a for k, v in small_images(275.0, 260.0).items() for a in ("--set", f"{k}={v}")]  # the plane's


@pytest.mark.slow
def test_the_wheel_ships_the_assets_and_runs_outside_the_repository(installed: Path, tmp_path: Path):
    """From a folder outside the checkout, the installed ``dvs`` finds its scenarios, lessons and
    textures, makes a headless run, and serves the demonstrator until SIGTERM."""
    python = str(installed / "python")
    probe = (
        "import dvs_core, dvs_core.shipped as s; from dvs_core.scenarios import list_scenarios;"
        "from dvs_core.lessons import list_lessons; from dvs_core.world.textures import PHOTOS;"
        "print(dvs_core.__file__, s.asset_dir('scenarios'), len(list_scenarios()), len(list_lessons()),"
        "len(PHOTOS))"
    )
    out = subprocess.run([python, "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    module, scenarios, n_sc, n_les, n_photo = out.stdout.split()
    assert not Path(module).is_relative_to(ROOT) and not Path(scenarios).is_relative_to(ROOT), out.stdout
    assert (int(n_sc), int(n_les), int(n_photo)) == (7, 8, 7), out.stdout
    print(f"\ninstalled: {module}\nassets: {scenarios} ({n_sc} scenarios, {n_les} lessons, {n_photo} photos)")

    budget = ["--set", "stop.max_steps=3", "--no-figures", "--quiet", "--out", str(tmp_path / "run")]
    run = subprocess.run(
        [str(installed / "dvs"), "run", "plane", *SMALL, *budget],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 1, run.stderr  # the budget ends it: not converged
    assert '"status": "budget"' in run.stdout and (tmp_path / "run" / "telemetry.csv").exists(), run.stdout
    print(f"dvs run plane (3 steps) in {tmp_path}: exit {run.returncode}, budget, telemetry.csv written")

    api, view = free_port(), free_port()
    ports = ["--api-port", str(api), "--viser-port", str(view)]
    serve = subprocess.Popen(
        [str(installed / "dvs"), "serve", "--scenario", "plane", *ports, *SMALL],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300
        while True:
            assert serve.poll() is None, serve.stdout.read() if serve.stdout else ""
            try:
                state = httpx.get(f"http://127.0.0.1:{api}/state", timeout=5)
                break
            except httpx.TransportError:
                assert time.monotonic() < deadline, "dvs serve did not answer"
                time.sleep(0.2)
        assert state.status_code == 200 and state.json()["scenario"] == "plane", state.text
    finally:
        serve.send_signal(signal.SIGTERM)
        output, _ = serve.communicate(timeout=60)
    assert serve.returncode == 0, output
    assert "dvs serve: stopped" in output
    print(f"dvs serve: GET /state {state.status_code} scenario {state.json()['scenario']}; SIGTERM: exit 0")
