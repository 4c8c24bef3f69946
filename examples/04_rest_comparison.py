"""Drive the demonstrator over REST: two scripted runs of one task that differ in one setting.

By default it starts its own server on free loopback ports (the same one `dvs serve` runs); give
``--url http://127.0.0.1:8000`` to use a running `dvs serve` instead.

    python examples/04_rest_comparison.py [--quick] [--url URL]
"""

import sys
import time

import httpx

from dvs_core.scenarios import small_images

VARIANTS = {"K̂ = K (+10 %)": {}, "K̂ focal +80 %": {"assumed.au": 900.0, "assumed.av": 900.0}}


def compare(url: str, base: dict) -> None:
    with httpx.Client(base_url=url, timeout=30.0) as api:
        ids = {}
        for name, change in VARIANTS.items():
            scaled = {k: v / 2 for k, v in change.items()} if base else change  # --quick halves focals
            r = api.post("/runs", json={"scenario": "plane", "overrides": {**base, **scaled}})
            r.raise_for_status()
            ids[name] = r.json()["id"]
        for name, run_id in ids.items():
            while (run := api.get(f"/runs/{run_id}").json())["status"] in ("queued", "running"):
                time.sleep(0.5)
            s = run["summary"]
            print(f"{name:16s} {s['status']:10s} {s['steps']:4d} steps  "
                  f"{s['final_translation_mm']:.3f} mm  {s['final_rotation_deg']:.4f}°")


if __name__ == "__main__":
    base = small_images(275.0, 275.0) if "--quick" in sys.argv else {}
    if "--url" in sys.argv:
        compare(sys.argv[sys.argv.index("--url") + 1], base)
    else:
        from app.serve import Demo, free_port

        demo = Demo("plane", viser_port=free_port(), api_port=free_port())
        demo.start(play=False)
        try:
            compare(demo.api_url, base)
        finally:
            demo.close()
