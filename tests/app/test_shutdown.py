"""A clean shutdown: SIGTERM stops a busy `dvs serve` — the playing loop, a scripted run,
an open viewer websocket and REST keep-alive connections — exits 0 and frees both ports.  Its time is
bounded by the shutdown's own deadlines (Demo.close: about 7 s in all, however loaded the machine);
idle it takes 2–3 s, which the test prints."""

from __future__ import annotations

import signal
import socket
import time

import httpx
import pytest
import viser
import websockets.sync.client as wsc


@pytest.mark.slow
def test_sigterm_stops_everything_within_its_deadlines_and_frees_the_ports(spawn, small):
    server = spawn("--play", "--rate", "0")  # playing flat out
    api_port, viser_port = server.ports
    with httpx.Client(base_url=server.api, timeout=30) as c:
        run = c.post("/runs", json={"overrides": {**small, "stop.max_steps": 10000}})
        assert run.status_code == 202, run.text
        deadline = time.monotonic() + 60
        while c.get(f"/runs/{run.json()['id']}").json()["step"] < 2 or c.get("/state").json()["step"] < 2:
            assert time.monotonic() < deadline, "the loop and the scripted run should be stepping"
            time.sleep(0.1)
        ws = wsc.connect(
            f"ws://127.0.0.1:{viser_port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None
        )
        try:
            t = time.monotonic()
            server.proc.send_signal(signal.SIGTERM)
            server.proc.wait(timeout=30)
            took = time.monotonic() - t
        finally:
            ws.close()
    out = server.stop()
    print(f"\nshutdown: {took:.2f} s after SIGTERM")
    assert server.proc.returncode == 0, out
    assert out.rstrip().endswith("dvs serve: stopped") and "Traceback" not in out, out
    assert took < 15.0  # the deadlines' sum and a margin: a part that ignored its deadline would hang
    for p in (api_port, viser_port):
        with socket.socket() as s:  # free again: a new server can listen there (as servers do, it
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # ignores closed connections
            s.bind(("127.0.0.1", p))  # still in TIME_WAIT)
            s.listen()
