"""Section IV of Silveira & Malis 2012: photogeometric direct image registration with ESM.

Public API::

    from dvs_core.estimation import DirectEstimator, EstimatorOptions, Registration
    est = DirectEstimator(reference_image, region, K_hat, options=EstimatorOptions(...))
    r = est.initialise(image); r = est.track(image, twist, dt)
"""

from dvs_core.estimation.estimator import DirectEstimator
from dvs_core.estimation.options import EstimatorOptions
from dvs_core.estimation.result import Registration

__all__ = ["DirectEstimator", "EstimatorOptions", "Registration"]
