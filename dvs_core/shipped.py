"""Where the shipped data files are: the top-level ``assets/`` folder, installed as the package
``dvs_core.assets`` (pyproject.toml's package-dir).  importlib.resources finds it the same way in a
checkout (editable install), from a wheel and in the Docker image."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def asset_dir(kind: str) -> Path:
    """The folder of shipped ``kind`` files ("scenarios", "lessons", "textures") on the file system."""
    return Path(str(files("dvs_core.assets").joinpath(kind)))
