"""Predicted observations of known landmarks and their uncertainty (Blanco et al. 2012, Sec. I).

A prediction j is a Gaussian in observation space with mean h_j = h(s_t, j) and covariance
S_jj = (H P Hᵀ)_jj; an observation z_i paired with it has the innovation ν = z_i − h_j whose
covariance is S = S_jj + R, with R the observation noise.  The joint covariance of several
pairings {(i_a, j_a)} is [(H P Hᵀ)_{j_a j_b}] + blockdiag(R): predictions are correlated through
the vehicle/map state, observation noises are independent of each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

__all__ = ["Predictions", "wrap_angle"]


def wrap_angle(a: ArrayLike) -> F64:
    """Wrap angles (radians) to the half-open interval (−π, π]."""
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def _symmetric(name: str, A: F64) -> None:
    scale = max(1.0, float(np.abs(A).max(initial=0.0)))
    if not np.allclose(A, np.swapaxes(A, -1, -2), rtol=1e-9, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric")


def _check_joint(P: F64, R: F64, M: int, k: int) -> None:
    """The joint innovation covariance of all M predictions, P + blockdiag(R), must be symmetric positive
    definite: every joint covariance JCBB builds is one of its principal submatrices, hence SPD too."""
    if M == 0:
        return
    joint = P.copy()
    a = np.arange(M)
    joint.reshape(M, k, M, k)[a, :, a, :] += R
    try:
        np.linalg.cholesky(joint)
    except np.linalg.LinAlgError:
        lowest = np.linalg.eigvalsh(Predictions.marginal(P, R, M, k))[:, 0]
        if np.any(lowest <= 0.0):
            bad = int(np.argmin(lowest))
            raise ValueError(f"cov: S_jj + R of prediction {bad} is not positive definite") from None
        smallest = float(np.linalg.eigvalsh(joint)[0])
        raise ValueError(
            f"cov: the joint innovation covariance P + blockdiag(R) ({M * k}x{M * k}) is not positive "
            f"definite (smallest eigenvalue {smallest:.3g})"
        ) from None


@dataclass(frozen=True)
class Predictions:
    """M predicted observations of dimension k with their covariance.

    Args:
        h: (M, k) predicted observation means.
        cov: either the full joint covariance (M·k, M·k) of the predictions (e.g. H P Hᵀ of an
            EKF, block (a, b) = cross-covariance of predictions a and b) or independent per-prediction
            covariances (M, k, k).
        R: (k, k) observation noise added to every innovation covariance (default: zero).
        angular: indices of the components that are angles; their innovations are wrapped to (−π, π].

    ``P`` is the joint covariance (M·k, M·k) in either case (block-diagonal for independent input).
    ``P + blockdiag(R)`` must be symmetric positive definite (checked here, a ValueError naming ``cov``).
    """

    h: F64
    cov: F64
    R: F64 | None = None
    angular: tuple[int, ...] = ()
    P: F64 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        h = np.asarray(self.h, dtype=float)
        if h.ndim != 2 or h.shape[1] == 0:
            raise ValueError(f"h must be an (M, k) array with k >= 1, got shape {h.shape}")
        M, k = h.shape
        cov = np.asarray(self.cov, dtype=float)
        R = np.zeros((k, k)) if self.R is None else np.asarray(self.R, dtype=float)
        if R.shape != (k, k):
            raise ValueError(f"R must be ({k}, {k}) for k={k}, got shape {R.shape}")
        if cov.shape == (M, k, k):
            P = np.zeros((M * k, M * k))
            for j in range(M):
                P[j * k : (j + 1) * k, j * k : (j + 1) * k] = cov[j]
        elif cov.shape == (M * k, M * k):
            P = cov
        else:
            raise ValueError(
                f"cov must be the joint ({M * k}, {M * k}) covariance or per-prediction ({M}, {k}, {k}), "
                f"got shape {cov.shape}"
            )
        for name, A in (("h", h), ("cov", cov), ("R", R)):
            if not np.all(np.isfinite(A)):
                raise ValueError(f"{name} contains NaN or inf")
        _symmetric("cov", cov)
        _symmetric("R", R)
        angular = tuple(int(c) for c in self.angular)
        if any(not 0 <= c < k for c in angular):
            raise ValueError(f"angular indices must lie in [0, {k}), got {angular}")
        _check_joint(P, R, M, k)
        for name, value in (("h", h), ("cov", cov), ("R", R), ("angular", angular), ("P", P)):
            object.__setattr__(self, name, value)

    @staticmethod
    def marginal(P: F64, R: F64, M: int, k: int) -> F64:
        """(M, k, k) individual innovation covariances S_j = P_jj + R."""
        blocks = P.reshape(M, k, M, k)[np.arange(M), :, np.arange(M), :]
        return blocks + R

    @property
    def M(self) -> int:
        return self.h.shape[0]

    @property
    def k(self) -> int:
        return self.h.shape[1]

    @property
    def S(self) -> F64:
        """(M, k, k) individual innovation covariances S_j = P_jj + R."""
        assert self.R is not None
        return self.marginal(self.P, self.R, self.M, self.k)

    def innovations(self, z: F64) -> F64:
        """(N, M, k) innovations ν_ij = z_i − h_j, angular components wrapped to (−π, π]."""
        nu = z[:, None, :] - self.h[None, :, :]
        for c in self.angular:
            nu[..., c] = wrap_angle(nu[..., c])
        return nu

    def joint_cov(self, js: ArrayLike) -> F64:
        """Joint innovation covariance (n·k, n·k) of pairings with predictions ``js`` (in that order)."""
        assert self.R is not None
        js = np.asarray(js, dtype=int)
        k = self.k
        rows = (js[:, None] * k + np.arange(k)).ravel()
        return self.P[np.ix_(rows, rows)] + np.kron(np.eye(len(js)), self.R)

    def check_observations(self, z: ArrayLike) -> F64:
        """Validate observations ``z`` against these predictions; returns them as an (N, k) array."""
        z = np.asarray(z, dtype=float)
        if z.ndim == 1 and z.size == 0:
            z = z.reshape(0, self.k)
        if z.ndim != 2 or z.shape[1] != self.k:
            raise ValueError(f"z must be an (N, {self.k}) array matching h, got shape {z.shape}")
        if not np.all(np.isfinite(z)):
            raise ValueError("z contains NaN or inf")
        return z
