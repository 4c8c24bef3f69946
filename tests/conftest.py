"""Shared by every test folder: a temporary data folder for `dvs serve`, and the two-thread split of
the numba kernels on any machine."""

from __future__ import annotations

import os
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import pytest

from dvs_core import parallel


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


@pytest.fixture()
def helper_thread(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """dvs_core.parallel's helper thread, as a machine with two cores or more has it, whatever this
    machine has (pinned to one core, it has none): the kernels' split into parts runs for real."""
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dvs-part")
    monkeypatch.setattr(parallel, "_POOL", pool)
    yield
    pool.shutdown()
