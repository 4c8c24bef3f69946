"""2-D range-bearing EKF-SLAM simulator: the testbed of Blanco et al. 2012 (MRPT's bench, docs/design.md §5).

A robot drives one loop of a circle through a random map of point landmarks and observes
(range, bearing) to those in its field of view; optional spurious readings are added.  The EKF
state is (x, y, θ, l₁ₓ, l₁ᵧ, …) and every step it associates the observations with the predictions of
the map landmarks near the sensor field (:func:`dvs_core.association.associate`), updates with the
pairings and initialises a new landmark for every unpaired observation.  Ground-truth landmark ids
score each decision: a pairing is a true positive (TP) if it is with the map landmark created from
the same true landmark, else a false positive (FP); an unpaired observation is a false negative (FN)
if its true landmark is already in the map, else a true negative (TN).

Models (bearing wrapped to (−π, π]):
    motion       x' = x + d cos θ,  y' = y + d sin θ,  θ' = θ + Δθ   with odometry u = (d, Δθ);
    observation  r = |l − p|,  b = atan2(l_y − y, l_x − x) − θ;
    inverse      l = p + r (cos(θ + b), sin(θ + b)).
The filter's noise levels are the true ones times ``overestimate`` (1.2 in the paper's bench).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dvs_core.association.api import Method, associate
from dvs_core.association.compatibility import Metric
from dvs_core.association.predictions import F64, Predictions, wrap_angle

__all__ = ["EKFSlam", "RunCounts", "SlamConfig", "World", "make_world", "observe", "simulate"]


@dataclass(frozen=True)
class SlamConfig:
    """Bench parameters; lengths in metres, angles in degrees (docs/design.md §2: degrees at the edges)."""

    n_landmarks: int = 70
    map_half_size: float = 8.0  # landmarks uniform in [−s, s]²
    loop_radius: float = 4.0
    steps: int = 250
    range_min: float = 0.5
    range_max: float = 5.0
    fov_deg: float = 140.0
    sigma_range: float = 0.03
    sigma_bearing_deg: float = 0.5
    sigma_odo_d: float = 0.02
    sigma_odo_theta_deg: float = 0.2
    overestimate: float = 1.2
    spurious: float = 0.0  # mean number of spurious readings per step (Poisson)
    window_margin: float = 1.0  # predictions for map landmarks within the field enlarged by this (m)

    def __post_init__(self) -> None:
        if self.n_landmarks < 1 or self.steps < 1:
            raise ValueError("n_landmarks and steps must be positive")
        if not 0.0 < self.range_min < self.range_max:
            raise ValueError("need 0 < range_min < range_max")
        if self.spurious < 0 or self.overestimate <= 0:
            raise ValueError("spurious must be >= 0 and overestimate > 0")

    @property
    def R_true(self) -> F64:
        return np.diag([self.sigma_range, np.deg2rad(self.sigma_bearing_deg)]) ** 2

    @property
    def Q_true(self) -> F64:
        return np.diag([self.sigma_odo_d, np.deg2rad(self.sigma_odo_theta_deg)]) ** 2


@dataclass(frozen=True)
class World:
    """One Monte-Carlo run's ground truth and sensor data, shared by every method (common random numbers).

    ``poses`` (steps+1, 3) true poses; ``odometry`` (steps, 2) noisy (d, Δθ); ``z[t]`` (N_t, 2)
    observations at step t (after the t-th motion), ``ids[t]`` their true landmark ids (−1 = spurious).
    """

    landmarks: F64
    poses: F64
    odometry: F64
    z: list[F64]
    ids: list[NDArray[np.int_]]


def move(pose: F64, u: F64) -> F64:
    """Motion model: advance d along the heading, then turn by Δθ; u = (d, Δθ)."""
    x, y, th = pose
    return np.array([x + u[0] * np.cos(th), y + u[0] * np.sin(th), wrap_angle(th + u[1])])


def observe(pose: F64, points: F64) -> F64:
    """(range, bearing) of ``points`` (n, 2) from ``pose`` (x, y, θ)."""
    d = points - pose[:2]
    return np.column_stack([np.hypot(d[:, 0], d[:, 1]), wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - pose[2])])


def make_world(cfg: SlamConfig, rng: np.random.Generator) -> World:
    """Random map, the true loop, noisy odometry and the observations (with spurious readings)."""
    s = cfg.map_half_size
    landmarks = rng.uniform(-s, s, size=(cfg.n_landmarks, 2))
    step_turn = 2.0 * np.pi / cfg.steps
    true_u = np.tile([2.0 * cfg.loop_radius * np.sin(step_turn / 2.0), step_turn], (cfg.steps, 1))  # chords
    poses = np.empty((cfg.steps + 1, 3))
    poses[0] = [cfg.loop_radius, 0.0, np.pi / 2 + step_turn / 2]
    for t, u in enumerate(true_u):
        poses[t + 1] = move(poses[t], u)
    odometry = true_u + rng.normal(size=true_u.shape) * np.sqrt(np.diag(cfg.Q_true))
    half_fov = np.deg2rad(cfg.fov_deg) / 2
    sigma = np.sqrt(np.diag(cfg.R_true))
    zs, ids = [], []
    for t in range(1, cfg.steps + 1):
        rb = observe(poses[t], landmarks)
        in_range = (rb[:, 0] >= cfg.range_min) & (rb[:, 0] <= cfg.range_max)
        seen = np.flatnonzero(in_range & (np.abs(rb[:, 1]) <= half_fov))
        z = rb[seen] + rng.normal(size=(seen.size, 2)) * sigma
        n_sp = rng.poisson(cfg.spurious)
        clutter = np.column_stack(
            [rng.uniform(cfg.range_min, cfg.range_max, n_sp), rng.uniform(-half_fov, half_fov, n_sp)]
        )
        order = rng.permutation(seen.size + n_sp)
        z_all = np.vstack([z, clutter])[order]
        z_all[:, 1] = wrap_angle(z_all[:, 1])
        zs.append(z_all)
        ids.append(np.concatenate([seen, np.full(n_sp, -1)])[order])
    return World(landmarks=landmarks, poses=poses, odometry=odometry, z=zs, ids=ids)


class EKFSlam:
    """EKF over (x, y, θ, landmarks…) with the filter noises ``Q`` (odometry) and ``R`` (sensor).

    ``truth[m]`` is the true id of the landmark that created map landmark m (−1: a spurious reading),
    used for scoring only.  State and covariance live in buffers grown by doubling; every product
    touches only the columns of the robot and the landmarks involved.
    """

    def __init__(self, pose: F64, Q: F64, R: F64, capacity: int = 64) -> None:
        self._x = np.zeros(3 + 2 * capacity)
        self._P = np.zeros((self._x.size, self._x.size))
        self._x[:3] = pose
        self.dim = 3
        self.Q, self.R = Q, R
        self.truth: list[int] = []

    @property
    def x(self) -> F64:
        return self._x[: self.dim]

    @property
    def P(self) -> F64:
        return self._P[: self.dim, : self.dim]

    @property
    def n_landmarks(self) -> int:
        return (self.dim - 3) // 2

    def predict(self, u: F64) -> None:
        """EKF prediction with odometry u = (d, Δθ): P ← F P Fᵀ + G Q Gᵀ on the pose rows/columns."""
        th = self.x[2]
        F = np.array([[1.0, 0.0, -u[0] * np.sin(th)], [0.0, 1.0, u[0] * np.cos(th)], [0.0, 0.0, 1.0]])
        G = np.array([[np.cos(th), 0.0], [np.sin(th), 0.0], [0.0, 1.0]])
        self.x[:3] = move(self.x[:3], u)
        P = self.P
        P[:3, :] = F @ P[:3, :]
        P[:, :3] = P[:, :3] @ F.T
        P[:3, :3] += G @ self.Q @ G.T

    @staticmethod
    def columns(ms: NDArray[np.int_]) -> NDArray[np.int_]:
        """State indices of the robot followed by those of landmarks ``ms``."""
        return np.concatenate([np.arange(3), (3 + 2 * ms[:, None] + np.arange(2)).ravel()])

    def jacobian(self, ms: NDArray[np.int_]) -> tuple[F64, F64]:
        """Predicted observations h (n, 2) of landmarks ``ms`` and the Jacobian H (2n, 3 + 2n) with
        respect to the state entries :meth:`columns` (ms)."""
        p = self.x[:3]
        d = self.x[3:].reshape(-1, 2)[ms] - p[:2]
        q = np.einsum("ij,ij->i", d, d)
        r = np.sqrt(q)
        h = np.column_stack([r, wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - p[2])])
        n = ms.size
        H = np.zeros((2 * n, 3 + 2 * n))
        rows, c = 2 * np.arange(n), 3 + 2 * np.arange(n)
        H[rows, 0], H[rows, 1] = -d[:, 0] / r, -d[:, 1] / r
        H[rows + 1, 0], H[rows + 1, 1], H[rows + 1, 2] = d[:, 1] / q, -d[:, 0] / q, -1.0
        H[rows, c], H[rows, c + 1] = d[:, 0] / r, d[:, 1] / r
        H[rows + 1, c], H[rows + 1, c + 1] = -d[:, 1] / q, d[:, 0] / q
        return h, H

    def visible(self, cfg: SlamConfig) -> NDArray[np.int_]:
        """Map landmarks whose predicted position lies in the sensor field enlarged by the margin."""
        if self.n_landmarks == 0:
            return np.zeros(0, dtype=int)
        rb = observe(self.x[:3], self.x[3:].reshape(-1, 2))
        margin = cfg.window_margin
        half_fov = np.deg2rad(cfg.fov_deg) / 2 + margin / cfg.range_max
        ok = (rb[:, 0] <= cfg.range_max + margin) & (np.abs(rb[:, 1]) <= half_fov)
        return np.flatnonzero(ok)

    def predictions(self, ms: NDArray[np.int_]) -> Predictions:
        """Predictions of landmarks ``ms`` with their full joint covariance H P Hᵀ (bearing angular)."""
        h, H = self.jacobian(ms)
        cols = self.columns(ms)
        HPHt = H @ self.P[np.ix_(cols, cols)] @ H.T
        return Predictions(h=h, cov=0.5 * (HPHt + HPHt.T), R=self.R, angular=(1,))

    def update(self, z: F64, ms: NDArray[np.int_]) -> None:
        """EKF update with observations z (n, 2) paired with landmarks ``ms``: K = P Hᵀ S⁻¹,
        x ← x + K ν, P ← P − K S Kᵀ, computed as P − sym((P Hᵀ) Kᵀ) to keep P symmetric."""
        if ms.size == 0:
            return
        h, H = self.jacobian(ms)
        cols = self.columns(ms)
        nu = z - h
        nu[:, 1] = wrap_angle(nu[:, 1])
        PHt = self.P[:, cols] @ H.T
        S = H @ PHt[cols] + np.kron(np.eye(ms.size), self.R)
        K = np.linalg.solve(S, PHt.T).T
        self.x[:] += K @ nu.ravel()
        self.x[2] = wrap_angle(self.x[2])
        U = PHt @ K.T
        self.P[:] -= 0.5 * (U + U.T)

    def add_landmarks(self, z: F64, truth: NDArray[np.int_]) -> None:
        """Initialise new landmarks from observations z (n, 2) by the inverse observation model
        l = p + r (cos(θ+b), sin(θ+b)); their errors are correlated through the pose."""
        n = z.shape[0]
        if n == 0:
            return
        if self.dim + 2 * n > self._x.size:
            size = max(2 * self._x.size, self.dim + 2 * n)
            x, P = np.zeros(size), np.zeros((size, size))
            x[: self.dim], P[: self.dim, : self.dim] = self.x, self.P
            self._x, self._P = x, P
        x, y, th = self.x[:3]
        r, a = z[:, 0], th + z[:, 1]
        c, s_ = np.cos(a), np.sin(a)
        G_pose = np.zeros((n, 2, 3))
        G_pose[:, 0, 0] = G_pose[:, 1, 1] = 1.0
        G_pose[:, 0, 2], G_pose[:, 1, 2] = -r * s_, r * c
        Gz = np.stack([np.column_stack([c, -r * s_]), np.column_stack([s_, r * c])], axis=1)
        Gr = G_pose.reshape(2 * n, 3)
        old, new = slice(0, self.dim), slice(self.dim, self.dim + 2 * n)
        P_lx = Gr @ self.P[:3, :]
        noise = Gz @ self.R @ Gz.transpose(0, 2, 1)
        self._P[new, old], self._P[old, new] = P_lx, P_lx.T
        self._P[new, new] = Gr @ self.P[:3, :3] @ Gr.T
        for i in range(n):
            block = slice(self.dim + 2 * i, self.dim + 2 * i + 2)
            self._P[block, block] += noise[i]
        self._x[new] = np.column_stack([x + r * c, y + r * s_]).ravel()
        self.dim += 2 * n
        self.truth.extend(int(t) for t in truth)


@dataclass(frozen=True)
class RunCounts:
    """Per-step counts of one run (arrays of length ``steps``) and the final position error (m).

    ``fp_clutter`` counts the false positives whose observation was a spurious reading; ``nodes`` the
    JCBB search nodes (0 for NN) and ``budget_hit`` the steps whose search stopped at its node budget.
    """

    tp: NDArray[np.int_]
    fp: NDArray[np.int_]
    fp_clutter: NDArray[np.int_]
    fn: NDArray[np.int_]
    tn: NDArray[np.int_]
    nodes: NDArray[np.int_]
    budget_hit: NDArray[np.int_]
    final_error: float


def simulate(world: World, cfg: SlamConfig, *, method: Method, metric: Metric) -> RunCounts:
    """Run the EKF-SLAM over ``world`` with one data-association method and metric; score every step."""
    f = cfg.overestimate**2
    ekf = EKFSlam(world.poses[0], Q=f * cfg.Q_true, R=f * cfg.R_true)
    counts = np.zeros((cfg.steps, 7), dtype=int)
    for t, (u, z, ids) in enumerate(zip(world.odometry, world.z, world.ids, strict=True)):
        ekf.predict(u)
        ms = ekf.visible(cfg)
        preds = ekf.predictions(ms)
        res = associate(z, preds, method=method, metric=metric)
        paired = np.flatnonzero(res.pairing >= 0)
        truth = np.asarray(ekf.truth, dtype=int)
        matched = truth[ms[res.pairing[paired]]] if paired.size else np.zeros(0, dtype=int)
        tp = np.count_nonzero((matched == ids[paired]) & (ids[paired] >= 0))
        new = np.flatnonzero(res.pairing < 0)
        known = np.isin(ids[new], truth[truth >= 0])
        n_fn = int(np.count_nonzero(known))
        clutter = int(np.count_nonzero(ids[paired] < 0))
        counts[t] = [tp, paired.size - tp, clutter, n_fn, new.size - n_fn, res.nodes, res.budget_hit]
        ekf.update(z[paired], ms[res.pairing[paired]])
        ekf.add_landmarks(z[new], ids[new])
    err = float(np.hypot(*(ekf.x[:2] - world.poses[-1, :2])))
    c = counts.T
    return RunCounts(c[0], c[1], c[2], c[3], c[4], c[5], c[6], final_error=err)
