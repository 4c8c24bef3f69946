"""Data association by matching likelihood vs squared Mahalanobis distance (Blanco et al., T-RO 2012).

Public surface: :class:`Predictions`, :func:`associate` → :class:`Association`, plus the building
blocks :func:`individual_compatibility`, :func:`joint_metrics`, :func:`chi2_threshold`.
"""

from dvs_core.association.api import Association, Method, associate
from dvs_core.association.compatibility import (
    IndividualCompatibility,
    Metric,
    chi2_threshold,
    individual_compatibility,
    joint_metrics,
)
from dvs_core.association.predictions import Predictions, wrap_angle

__all__ = [
    "Association",
    "IndividualCompatibility",
    "Method",
    "Metric",
    "Predictions",
    "associate",
    "chi2_threshold",
    "individual_compatibility",
    "joint_metrics",
    "wrap_angle",
]
