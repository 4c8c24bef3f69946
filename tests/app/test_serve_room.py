"""Serving a class (app.security): bound on every interface, the server answers for this machine's own
addresses and names and for ``--allow-host`` names, still refuses any other Host (DNS rebinding), and
prints the URLs to give the class with a warning when it has no token.  Requests go to loopback only,
with the Host a student's browser would send."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from app.sandbox import default_runs
from app.security import Policy, allowed_name, machine_addresses, machine_names, room_hosts


def _host(name: str, port: int) -> str:
    return f"[{name}]:{port}" if ":" in name else f"{name}:{port}"


def test_a_bind_on_every_interface_allows_the_machine_and_the_named_hosts_only():
    policy = Policy.for_bind("0.0.0.0", allow=("Class.Example",))
    ours = machine_addresses() | machine_names() | {"class.example", "localhost"}
    assert machine_addresses() - {"127.0.0.1", "::1"}, "no address beyond loopback to test with"
    for name in ours:
        assert policy.refuse("/state", {"host": _host(name, 8000)}, token=False, origin=False) is None, name
    for name in ("evil.example", "127.0.0.1.evil.example", "class.example.evil", "10.255.255.254"):
        refused = policy.refuse("/state", {"host": _host(name, 8000)}, token=False, origin=False)
        assert refused is not None and refused[0] == 403, name
    loopback = Policy.for_bind("127.0.0.1")  # on loopback nothing else is allowed
    for name in machine_names():
        assert loopback.refuse("/", {"host": _host(name, 80)}, token=False, origin=False), name
    assert set(room_hosts("0.0.0.0")) == (machine_addresses() - {"127.0.0.1", "::1"}) | machine_names()
    assert room_hosts("192.0.2.7") == ["192.0.2.7"]


@pytest.mark.parametrize("bad", ["a b", "evil/../x", "x" * 300, "", "host:8080:1"])
def test_allow_host_takes_host_names_and_addresses_only(bad):
    with pytest.raises(ValueError, match="--allow-host"):
        allowed_name(bad)


def test_dvs_serve_on_every_interface_answers_the_room_and_prints_its_urls(spawn):
    served = spawn("--host", "0.0.0.0", "--allow-host", "dvs.class.example")
    api, view = served.ports
    student = sorted(machine_addresses() - {"127.0.0.1", "::1"}, key=lambda a: (":" in a, a))[0]
    for name in (student, *machine_names(), "dvs.class.example"):
        r = httpx.get(f"http://127.0.0.1:{api}/state", headers={"host": _host(name, api)}, timeout=30)
        assert r.status_code == 200, (name, r.text)
        page = httpx.get(f"http://127.0.0.1:{view}/", headers={"host": _host(name, view)}, timeout=30)
        assert page.status_code == 200, name
    for name in ("evil.example", f"{student}.evil.example"):
        r = httpx.get(f"http://127.0.0.1:{api}/state", headers={"host": _host(name, api)}, timeout=30)
        assert r.status_code == 403 and "is not this server" in r.json()["detail"]
        assert httpx.get(f"http://127.0.0.1:{view}/", headers={"host": name}, timeout=30).status_code == 403
    out = served.stop()
    shown = f"[{student}]" if ":" in student else student
    assert f"dvs serve: for the class: http://{shown}:{view}  (REST http://{shown}:{api})" in out, out
    assert "warning: served beyond loopback without a token" in out


def test_dvs_serve_with_a_token_prints_the_presenter_link_and_no_warning(spawn):
    served = spawn("--host", "0.0.0.0", "--token", "class-key")
    api, view = served.ports
    link = httpx.get(f"http://127.0.0.1:{view}/?key=class-key", timeout=30)
    assert link.status_code == 303 and link.headers["location"] == "/"
    assert httpx.get(f"http://127.0.0.1:{api}/state", timeout=30).status_code == 401  # REST wants it too
    out = served.stop()
    presenter = f"dvs serve: presenter: http://0.0.0.0:{view}/?key=class-key  (drives the run; every"
    assert presenter in out, out
    own = f"dvs serve: own runs: a watcher may take one ({default_runs()} at once, ended 10 min after its"
    assert own in out, out
    assert "without a token" not in out


def test_dvs_serve_refuses_a_bad_count_of_own_runs_in_one_line():
    r = subprocess.run(
        [str(Path(sys.executable).with_name("dvs")), "serve", "--own-runs", "-1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and r.stderr.strip() == "dvs serve: the number of own runs must be >= 0, got -1"
