"""Worker of ``dvs bench registration --startup``: times one source tree's estimator start-up.

Run as ``python -c SOURCE DATA.npz OUT.json`` in a fresh process whose ``dvs_core`` is the tree under
test, so that the same code measures today's tree and an older revision (it uses only the estimator's
public API: ``DirectEstimator(image, region, K̂, options=...)``, ``initialise``, ``track``,
``Registration.warp``).  DATA holds the reference and current images, the tracking frames, the region,
K̂, the options (JSON), the repeat count and the template pixels to warp; OUT receives, per phase, the
(wall, CPU) seconds of the first call in the process and of every warm repeat, and the warped pixels of
the first ``initialise`` (the caller scores them with the ground truth it keeps).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np


def _clock() -> np.ndarray:
    return np.array([time.perf_counter(), time.process_time()])


def run(data_path: str, out_path: str) -> None:
    from dvs_core.camera import Camera
    from dvs_core.estimation import DirectEstimator, EstimatorOptions

    d = np.load(data_path)
    w, h, au, av, u0, v0 = (float(v) for v in d["k_hat"])  # width, height, αu, αv, u0, v0
    K_hat = Camera(width=int(w), height=int(h), au=au, av=av, u0=u0, v0=v0)
    options = EstimatorOptions(**json.loads(str(d["options"])))
    region = tuple(int(v) for v in d["region"])
    ref, cur, frames = d["reference"], d["current"], d["frames"]
    times: dict[str, list[list[float]]] = {"constructor": [], "initialise": [], "track": []}
    warped = None
    for _ in range(int(d["repeats"]) + 1):  # the first repeat is the process's first call
        t0 = _clock()
        est = DirectEstimator(ref, region, K_hat, options=options)
        t1 = _clock()
        r = est.initialise(cur)
        t2 = _clock()
        for frame in frames:
            est.track(frame)
        t3 = _clock()
        times["constructor"].append(list(t1 - t0))
        times["initialise"].append(list(t2 - t1))
        times["track"].append(list((t3 - t2) / max(len(frames), 1)))
        if warped is None:
            warped = r.warp(d["pixels"]) if r.ok else np.full_like(d["pixels"], np.nan)
    with open(out_path, "w") as f:
        json.dump({"times": times, "warped": np.asarray(warped).tolist()}, f)


if __name__ == "__main__":
    run(sys.argv[1], sys.argv[2])
