"""The Estimator protocol: both estimators read K̂ from the one owner they were given, and the loop's
use of them type-checks against the protocol (mypy, ``make test``)."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import K_HAT, Scene, displaced, reference, render

from dvs_core.camera import SharedCamera
from dvs_core.estimation import DirectEstimator, Estimator, FeatureEstimator

REGION = (200, 120, 240, 240)
SADDLE = Scene(k=1.0, size=0.5)


@pytest.mark.parametrize("kind", [DirectEstimator, FeatureEstimator])
def test_both_estimators_read_k_hat_from_their_owner_and_register(kind):
    owner = SharedCamera(K_HAT)
    est: Estimator = kind(reference(SADDLE), REGION, owner)
    assert est.intrinsics is owner  # a live change of K̂ is made on the owner, never on the estimator
    img = render(SADDLE, displaced([1.0, -1.0, -1.0], [0.5, -0.5, 1.0]))
    r = est.initialise(img)
    assert r.ok and r.rms < 3.0
    r = est.track(img, twist=np.zeros(6), dt=0.01)
    assert r.ok
    x0, y0, w, h = REGION
    err = est.error_image(img, r)
    assert err.shape == (h, w) and np.isnan(err[~est.template.mask[y0 : y0 + h, x0 : x0 + w]]).all()
