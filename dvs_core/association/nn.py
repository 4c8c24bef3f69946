"""Nearest-neighbour data association, global greedy form (Blanco et al. 2012, Sec. II).

Repeatedly take the best remaining individually compatible pair (lowest d² for SMD, highest log ML
for ML); each observation and each prediction is used at most once.  No joint test.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dvs_core.association.compatibility import IndividualCompatibility, Metric

__all__ = ["nearest_neighbour"]


def nearest_neighbour(ic: IndividualCompatibility, metric: Metric) -> NDArray[np.int_]:
    """Pairing vector (N,) of prediction indices, −1 for observations left unpaired ("new")."""
    N, M = ic.compatible.shape
    pairing = np.full(N, -1, dtype=int)
    used = np.zeros(M, dtype=bool)
    obs, preds = np.nonzero(ic.compatible)
    order = np.argsort(ic.score(metric)[obs, preds], kind="stable")
    for i, j in zip(obs[order], preds[order], strict=True):
        if pairing[i] < 0 and not used[j]:
            pairing[i] = j
            used[j] = True
    return pairing
