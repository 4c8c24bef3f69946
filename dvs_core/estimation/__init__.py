"""Section IV of Silveira & Malis 2012: photogeometric direct image registration with ESM, and the
feature-based baseline the paper argues against, behind one interface (:class:`Estimator`).

Public API::

    from dvs_core.estimation import DirectEstimator, EstimatorOptions, Registration
    est = DirectEstimator(reference_image, region, K_hat, options=EstimatorOptions(...))
    r = est.initialise(image); r = est.track(image, twist, dt)

    from dvs_core.estimation import FeatureEstimator, FeatureEstimatorOptions
    est = FeatureEstimator(reference_image, region, K_hat, options=FeatureEstimatorOptions(...))
"""

from dvs_core.estimation.estimator import DirectEstimator
from dvs_core.estimation.feature_based import FeatureEstimator
from dvs_core.estimation.interface import Estimator
from dvs_core.estimation.options import EstimatorOptions, FeatureEstimatorOptions
from dvs_core.estimation.result import Registration

__all__ = [
    "DirectEstimator",
    "Estimator",
    "EstimatorOptions",
    "FeatureEstimator",
    "FeatureEstimatorOptions",
    "Registration",
]
