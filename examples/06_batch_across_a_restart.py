"""A study over REST that outlives its server: a batch of runs, the server killed half-way, restarted.

It starts `dvs serve` on free loopback ports with its own data folder, queues one batch (the plane
task with K̂'s focal lengths drawn from ×0.6–×1.6 of the true ones), kills the server with SIGKILL
once half of the runs are done, starts it again on the same folder and waits for the queue to drain.
Then it counts: done before the kill, cut by it (``interrupted``), resumed after it; none may be lost.
Last, it exports one run as a zip (GET /runs/{id}/export).

    python examples/06_batch_across_a_restart.py [--quick] [--n 200] [--data DIR]
"""

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx

from app.serve import free_port
from dvs_core.scenarios import load_scenario, small_images


def serve(data: Path, sets: dict) -> tuple[subprocess.Popen, str]:
    api = free_port()
    cmd = [sys.executable, "-m", "app.cli", "serve", "--api-port", str(api), "--viser-port", str(free_port())]
    cmd += ["--data", str(data), *(a for k, v in sets.items() for a in ("--set", f"{k}={v}"))]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{api}"
    deadline = time.monotonic() + 120
    while True:
        try:
            httpx.get(f"{url}/state", timeout=2).raise_for_status()
            return proc, url
        except httpx.TransportError:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("dvs serve did not start") from None
            time.sleep(0.3)


def count(api: httpx.Client, batch: str) -> Counter:
    return Counter(r["status"] for r in api.get("/runs", params={"batch": batch, "limit": 10_000}).json())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="320×240 images, 6 runs of at most 100 steps")
    p.add_argument("--n", type=int, default=None, help="runs in the batch (default 200; --quick 6)")
    p.add_argument("--data", type=Path, default=None, help="data folder (default: a temporary one)")
    args = p.parse_args()
    n = args.n or (6 if args.quick else 200)
    true = load_scenario("plane").camera
    scale = 0.5 if args.quick else 1.0
    sets = small_images(275.0, 260.0) if args.quick else {}
    sweep = {
        "scenario": "plane",
        "overrides": {"stop.max_steps": 100} if args.quick else {},
        "random": {
            "assumed.au": {"low": 0.6 * true.au * scale, "high": 1.6 * true.au * scale},
            "assumed.av": {"low": 0.6 * true.av * scale, "high": 1.6 * true.av * scale},
        },
        "n": n,
        "seed": 1,
    }
    data = args.data or Path(tempfile.mkdtemp(prefix="dvs-study-"))
    t0 = time.monotonic()
    proc, url = serve(data, sets)
    with httpx.Client(base_url=url, timeout=60) as api:
        made = api.post("/runs/batch", json={"sweep": sweep})
        made.raise_for_status()
        batch, ids = made.json()["batch"], made.json()["ids"]
        print(f"queued batch {batch}: {len(ids)} runs in {data}")
        while count(api, batch)["done"] < n // 2:
            time.sleep(0.5)
        at_kill = count(api, batch)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    print(f"killed the server (SIGKILL) at {dict(at_kill)}")
    proc, url = serve(data, sets)
    try:
        with httpx.Client(base_url=url, timeout=60) as api:
            while (store := api.get("/runs/store").json())["queued"] + store["active"]:
                time.sleep(0.5)
            runs = api.get("/runs", params={"batch": batch, "limit": 10_000}).json()
            final = Counter(r["status"] for r in runs)
            ends = Counter(r["summary"]["status"] for r in runs if r["summary"])
            assert [r["id"] for r in runs] == ids, "a run of the batch is missing"
            resumed = final["done"] - at_kill["done"]
            print(
                f"after the restart: {len(runs)} of {n} runs listed (none lost): {at_kill['done']} done "
                f"before the kill, {final['interrupted']} interrupted by it, {resumed} resumed and done "
                "after it"
            )
            wall = time.monotonic() - t0
            print(f"how the {final['done']} done runs ended: {dict(ends)}; wall time {wall:.0f} s")
            export = api.get(f"/runs/{ids[0]}/export")
            export.raise_for_status()
            (data / f"dvs-{ids[0]}.zip").write_bytes(export.content)
            print(f"exported {ids[0]}: {data / f'dvs-{ids[0]}.zip'} ({len(export.content) / 1e3:.0f} kB)")
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)


if __name__ == "__main__":
    main()
