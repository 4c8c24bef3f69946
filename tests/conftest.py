"""Session-wide: the tests' `dvs serve` processes keep scripted runs in a folder of the session's."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest


@pytest.fixture(scope="session", autouse=True)
def data_home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """`dvs serve` stores scripted runs under $XDG_DATA_HOME/dvs unless told otherwise: every server a
    test starts, in-process or as a subprocess (which inherits the variable), uses a temporary one,
    never the user's own folder."""
    before = os.environ.get("XDG_DATA_HOME")
    os.environ["XDG_DATA_HOME"] = str(tmp_path_factory.mktemp("xdg-data"))
    yield
    if before is None:
        del os.environ["XDG_DATA_HOME"]
    else:
        os.environ["XDG_DATA_HOME"] = before
