"""Load test of a real `dvs serve` on loopback: the loop and /state stay fast under a crowd.

1. no load: the loop's rate over NOLOAD_S;
2. LOAD_S of CLIENTS concurrent clients, each sending a request every THINK_S on the mix
   /state 60 %, /telemetry (incremental, since its last `next`) 20 %, /images/current.png 10 %,
   PUT /gains 10 %; the loop's rate meanwhile;
3. a burst of BURST concurrent POST /run/reset.

All along, a probe in its own process asks for /state every 50 ms: its latencies are the server's,
free of the load generator's own queueing (the crowd's latencies, which include it, are printed too).

Goals: zero 5xx, /state p99 < 50 ms, the loop's rate under load within 20 % of its rate without.
Zero 5xx, the applied reset and a clean log are asserted; the timing goals depend on the machine and
its load (here the load generator shares the server's cores), so they are printed against the
measured figures (p50/p95/p99 per endpoint, rates), not asserted.  Run it alone with `make fuzz`.
"""

from __future__ import annotations

import asyncio
import random
import subprocess
import sys
import time
from collections import defaultdict

import httpx
import numpy as np
import pytest

CLIENTS, LOAD_S, NOLOAD_S, THINK_S, BURST = 50, 12.0, 4.0, 0.2, 60
RATE_HZ = 20  # the served loop's rate (--rate); the load must not slow it
P99_GOAL_MS, RATE_GOAL = 50.0, 0.8
MIX = (("state", 0.6), ("telemetry", 0.2), ("image", 0.1), ("gains", 0.1))
PROBE = """
import httpx, sys, time
with httpx.Client(base_url=sys.argv[1], timeout=30) as c:
    while True:
        t = time.time()
        code = c.get("/state").status_code
        print(t, time.time() - t, code, flush=True)
        time.sleep(0.05)
"""


async def _steps_per_s(c: httpx.AsyncClient, seconds: float) -> float:
    k0, t0 = (await c.get("/state")).json()["step"], time.perf_counter()
    await asyncio.sleep(seconds)
    k1, t1 = (await c.get("/state")).json()["step"], time.perf_counter()
    return (k1 - k0) / (t1 - t0)


async def _client(c: httpx.AsyncClient, until: float, lat: dict, codes: dict, seed: int) -> None:
    rng = random.Random(seed)
    since = 0
    await asyncio.sleep(rng.uniform(0, THINK_S))
    while time.perf_counter() < until:
        kind = rng.choices([k for k, _ in MIX], [w for _, w in MIX])[0]
        t = time.perf_counter()
        if kind == "state":
            r = await c.get("/state")
        elif kind == "telemetry":
            r = await c.get("/telemetry", params={"since": since})
            if r.status_code == 200:
                since = r.json()["next"]
        elif kind == "image":
            r = await c.get("/images/current.png")
        else:
            r = await c.put("/gains", json={"lam": round(rng.uniform(8.0, 12.0), 3)})
        lat[kind].append(time.perf_counter() - t)
        codes[r.status_code] += 1
        await asyncio.sleep(rng.expovariate(1.0 / THINK_S))


async def _burst(c: httpx.AsyncClient, lat: dict) -> list[int]:
    t = time.perf_counter()
    answers = await asyncio.gather(*(c.post("/run/reset") for _ in range(BURST)))
    lat["reset (burst)"].append(time.perf_counter() - t)
    return [r.status_code for r in answers]


async def _scenario(api: str) -> dict:
    limits = httpx.Limits(max_connections=CLIENTS + 10, max_keepalive_connections=CLIENTS + 10)
    async with httpx.AsyncClient(base_url=api, timeout=60.0, limits=limits) as c:
        assert (await c.post("/run/start")).status_code == 200
        await asyncio.sleep(2.0)  # past the first steps (initialisation, JIT)
        phases = {"no load": time.time()}
        idle = await _steps_per_s(c, NOLOAD_S)
        lat: dict = defaultdict(list)
        codes: dict = defaultdict(int)
        phases["load"] = time.time()
        until = time.perf_counter() + LOAD_S
        rate = asyncio.create_task(_steps_per_s(c, LOAD_S - 1.0))
        await asyncio.gather(*(_client(c, until, lat, codes, seed) for seed in range(CLIENTS)))
        loaded = await rate
        hz = (await c.get("/state")).json()["hz"]
        phases["burst"] = time.time()
        resets = await _burst(c, lat)
        await asyncio.sleep(1.0)
        phases["end"] = time.time()
        after = (await c.get("/state")).json()
    return dict(
        idle=idle, loaded=loaded, hz=hz, lat=lat, codes=codes, resets=resets, after=after, phases=phases
    )


def _probed(lines: list[str], phases: dict) -> tuple[dict, list[int]]:
    """The probe's /state latencies per phase, and its status codes."""
    samples = [(float(t), float(dt), int(code)) for t, dt, code in (ln.split() for ln in lines if ln.strip())]
    names, starts = list(phases), list(phases.values())
    out: dict = defaultdict(list)
    for t, dt, _ in samples:
        for name, t0, t1 in zip(names[:-1], starts[:-1], starts[1:], strict=True):
            if t0 <= t < t1:
                out[f"state probe ({name})"].append(dt)
    return out, [code for *_, code in samples]


@pytest.mark.slow
def test_a_crowd_of_clients_gets_no_5xx_and_the_loop_goes_on(spawn):
    server = spawn(
        "--rate", str(RATE_HZ), "--set", "stop.max_steps=13000", "--set", "stop.tol_v=1e-9"
    )
    probe = subprocess.Popen([sys.executable, "-c", PROBE, server.api], stdout=subprocess.PIPE, text=True)
    try:
        res = asyncio.run(_scenario(server.api))
    finally:
        probe.terminate()
    probed, probe_codes = _probed(probe.communicate(timeout=30)[0].splitlines(), res["phases"])
    log = server.stop()
    lat, codes = {**res["lat"], **probed}, res["codes"]
    print(f"\nload: {CLIENTS} clients × {LOAD_S:g} s, a request every ~{THINK_S:g} s each; {BURST} resets")
    print(f"{'endpoint':<24}{'n':>7}{'p50 ms':>9}{'p95 ms':>9}{'p99 ms':>9}")
    for kind, xs in sorted(lat.items()):
        p50, p95, p99 = 1e3 * np.percentile(xs, [50, 95, 99])
        print(f"{kind:<24}{len(xs):>7}{p50:>9.1f}{p95:>9.1f}{p99:>9.1f}")
    print(f"loop: {res['idle']:.1f} steps/s without load, {res['loaded']:.1f} under load (--rate {RATE_HZ})")
    print(f"status codes: {dict(codes)}; burst of resets: {sorted(set(res['resets']))}")
    p99 = max(1e3 * np.percentile(lat[f"state probe ({k})"], 99) for k in ("load", "burst"))
    ratio = res["loaded"] / res["idle"]
    met = {True: "met", False: "NOT met"}
    print(
        f"goals: /state p99 {p99:.1f} ms < {P99_GOAL_MS:g} ms {met[p99 < P99_GOAL_MS]}; "
        f"rate under load {ratio:.0%} of the rate without ≥ {RATE_GOAL:.0%} {met[ratio >= RATE_GOAL]}"
    )
    assert not any(code >= 500 for code in [*codes, *probe_codes])
    assert all(c in (200, 429) for c in res["resets"])
    assert res["resets"].count(200) >= 1 and res["after"]["step"] == 0  # the reset was applied
    assert "Traceback" not in log, log[-4000:]
    assert res["idle"] > 0 and res["loaded"] > 0 and res["hz"] > 0  # the loop ran throughout
