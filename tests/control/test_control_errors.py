"""Control errors (12)–(15), (16)–(17), (9)–(10), (4) against ground truth (docs/design.md §3)."""

import numpy as np
import pytest
from control_truth import CAMERA, K_HAT, PLANE_D, PLANE_N, pixel_of, projective_truth

from dvs_core.control import (
    CONTROL_ERRORS,
    modified_error,
    nonmetric_error,
    normalise,
    plane_error,
    pose_error,
)
from dvs_core.control.errors import Normalised, projective_rotation, translational_error
from dvs_core.geometry import inv_pose, make_pose, sl3_normalise, so3_exp

ON_PLANE = CAMERA.backproject([[250.0, 300.0]], [PLANE_D])[0]
OFF_PLANE = CAMERA.backproject([[400.0, 180.0]], [0.8])[0]  # 20 cm in front of the plane: ρ* ≠ 0


def random_pose(rng: np.random.Generator, trans: float, angle: float) -> np.ndarray:
    """T_wc = T_c*c with ‖t‖ = trans and rotation angle = angle about a random axis."""
    axis = rng.normal(size=3)
    direction = rng.normal(size=3)
    return make_pose(
        so3_exp(angle * axis / np.linalg.norm(axis)), trans * direction / np.linalg.norm(direction)
    )


def eps_of(T_wc: np.ndarray, m_star: np.ndarray, kind: str = "nonmetric", K_hat=CAMERA) -> np.ndarray:
    g = projective_truth(T_wc, m_star)
    return CONTROL_ERRORS[kind].evaluate(normalise(g.G, g.e, g.rho, pixel_of(m_star), K_hat), (g.R, g.t))


@pytest.mark.parametrize("m_star", [ON_PLANE, OFF_PLANE], ids=["plane", "nonplanar"])
def test_eq12_against_lemma_3_1_eq18(m_star):
    """With K̂ = K and det G = 1: ε_v = s ε_v(18) + (s − 1) m*' exactly; = (18) for the Euclidean scale."""
    rng = np.random.default_rng(1)
    z_star = m_star[2]
    for _ in range(50):
        g = projective_truth(random_pose(rng, rng.uniform(0, 0.4), rng.uniform(0, 2.5)), m_star)
        eps18 = ((g.R - np.eye(3)) @ m_star + g.t) / z_star
        eps_v = nonmetric_error(g.G, g.e, g.rho, pixel_of(m_star), CAMERA)[:3]
        assert np.allclose(eps_v, g.scale * eps18 + (g.scale - 1.0) * m_star / z_star, atol=1e-12)
        assert np.allclose(eps_v, (g.scale * g.m - m_star) / z_star, atol=1e-12)
        # the Euclidean scale G/s = K (R + t n*ᵀ/d*) K⁻¹ (no det normalisation) gives (18) itself
        euclid = Normalised(
            H=g.R + np.outer(g.t, PLANE_N) / PLANE_D, e_prime=g.t, m_star_prime=m_star / z_star, rho=g.rho
        )
        assert np.allclose(translational_error(euclid), eps18, atol=1e-12)


def test_scale_of_sl3_normalisation_is_first_order():
    """s = det(R + t n*ᵀ/d*)^(−1/3) = 1 − n*ᵀRᵀt/(3 d*) + O(t²): (12) and (18) agree to first order in t only
    when n*ᵀRᵀt = 0, and exactly for t ⟂ R n*."""
    g = projective_truth(make_pose(so3_exp([0.2, -0.1, 0.3]), [0.0, 0.0, 0.01]), OFF_PLANE)
    assert g.scale == pytest.approx(1.0 - (PLANE_N @ g.R.T @ g.t) / (3 * PLANE_D), abs=1e-4)
    R = so3_exp([0.2, -0.1, 0.3])
    t_perp = np.cross(R @ PLANE_N, [1.0, 0.0, 0.0]) * 0.3  # n*ᵀRᵀt = 0  ⇒  s = 1
    T_wc = inv_pose(make_pose(R, t_perp))
    g = projective_truth(T_wc, OFF_PLANE)
    assert g.scale == pytest.approx(1.0, abs=1e-12)
    eps18 = ((g.R - np.eye(3)) @ OFF_PLANE + g.t) / OFF_PLANE[2]
    assert np.allclose(nonmetric_error(g.G, g.e, g.rho, pixel_of(OFF_PLANE), CAMERA)[:3], eps18, atol=1e-12)


@pytest.mark.parametrize("theta", [0.3, 1.2, np.pi / 2 + 0.2, 2.8, np.pi - 1e-3])
def test_pure_rotation_gives_theta_u_eq25(theta):
    """t = 0 ⇒ H = R (K̂ = K), so ε_ω = ϑμ = θu on both branches of (14), and ε_v = (R − I) m*'."""
    u = np.array([0.3, -0.4, 0.866])
    u /= np.linalg.norm(u)
    R = so3_exp(theta * u)
    g = projective_truth(inv_pose(make_pose(R)), OFF_PLANE)
    assert np.allclose(g.R, R) and np.allclose(g.t, 0.0)
    eps = nonmetric_error(g.G, g.e, g.rho, pixel_of(OFF_PLANE), CAMERA)
    assert np.allclose(eps[3:], theta * u, atol=1e-8)
    assert np.allclose(eps[:3], (R - np.eye(3)) @ OFF_PLANE / OFF_PLANE[2], atol=1e-12)


@pytest.mark.parametrize("m_star", [ON_PLANE, OFF_PLANE], ids=["plane", "nonplanar"])
@pytest.mark.parametrize("K_hat", [CAMERA, K_HAT], ids=["K", "K_hat_900_800"])
def test_eps_zero_iff_pose_is_reference(m_star, K_hat):
    """ε = 0 at the reference; over random poses (up to 179.9°) ‖ε‖ stays away from 0."""
    assert np.allclose(eps_of(np.eye(4), m_star, K_hat=K_hat), 0.0, atol=1e-14)
    rng = np.random.default_rng(2)
    ratios = []
    for _ in range(400):
        trans = rng.uniform(0.0, 0.3)
        angle = rng.choice([rng.uniform(0.0, 1.0), rng.uniform(3.0, np.pi - 1e-4)])
        eps = eps_of(random_pose(rng, trans, angle), m_star, K_hat=K_hat)
        ratios.append(np.linalg.norm(eps) / (trans + angle))
    assert min(ratios) > 0.2  # measured 0.35–0.47 over the four cases


@pytest.mark.parametrize("kind", ["nonmetric", "modified", "plane", "pose"])
def test_local_isomorphism_jacobian_full_rank(kind):
    """Theorem 3.1: dε/d(pose) at the equilibrium is non-singular (all errors are local isomorphisms)."""
    h = 1e-6
    J = np.empty((6, 6))
    for i in range(6):
        xi = np.zeros(6)
        xi[i] = h
        v, w = xi[:3], xi[3:]
        J[:, i] = eps_of(make_pose(so3_exp(w), v), OFF_PLANE, kind, K_HAT) / h
    assert np.linalg.svd(J, compute_uv=False).min() > 0.1


@pytest.mark.parametrize("delta", [0.0, 1e-3])
def test_half_turn_is_seen_by_eq12_not_by_eq9(delta):
    """Rotation of π − δ about the optical axis, p* at the principal point: (9) vanishes (δ = 0) or is
    tiny, the modified (16) too, while (12) gives ϑ = π − δ (Theorem 3.1 vs the plane-based error)."""
    m_star = np.array([0.0, 0.0, 1.0])
    T_wc = make_pose(so3_exp([0.0, 0.0, np.pi - delta]))
    eps_pi = eps_of(T_wc, m_star, "plane")
    eps_mod = eps_of(T_wc, m_star, "modified")
    eps = eps_of(T_wc, m_star, "nonmetric")
    assert np.linalg.norm(eps_pi) <= 2.1 * delta + 1e-12
    assert np.linalg.norm(eps_mod) <= 2.1 * delta + 1e-12
    assert np.linalg.norm(eps[3:]) == pytest.approx(np.pi - delta, abs=1e-9)


def test_r_norm_above_one_clips_to_half_pi():
    """For a non-rotation H, ‖r‖ > 1 is possible: real(arcsin) = π/2 (14), finite and on branch tr ≥ 1."""
    G = sl3_normalise(np.array([[1.0, -3.0, 0.0], [3.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    n = normalise(G, np.zeros(3), 0.0, [0.0, 0.0], np.eye(3))
    assert np.linalg.norm(0.5 * (n.H - n.H.T)) > 1.0 and np.trace(n.H) >= 1.0
    assert np.allclose(projective_rotation(n.H), [0.0, 0.0, np.pi / 2])
    H2 = normalise(sl3_normalise(np.diag([-1.0, -1.0, 1.0]) @ G), np.zeros(3), 0.0, [0, 0], np.eye(3)).H
    assert np.trace(H2) < 1.0  # π − π/2, the axis flipped with r
    assert np.allclose(projective_rotation(H2), [0.0, 0.0, -np.pi / 2])


def test_error_definitions_on_a_known_pose_with_coarse_K_hat():
    """Each error against its formula written out from g and K̂ = (900, 800) (not the true K)."""
    T_wc = make_pose(so3_exp([0.1, -0.2, 0.15]), [0.05, -0.02, 0.1])
    g = projective_truth(T_wc, OFF_PLANE)
    p = pixel_of(OFF_PLANE)
    Kh = K_HAT.K
    H = np.linalg.inv(Kh) @ g.G @ Kh
    m1 = np.linalg.inv(Kh) @ np.append(p, 1.0)
    e1 = np.linalg.inv(Kh) @ g.e
    W = H - H.T
    vexW = np.array([W[2, 1], W[0, 2], W[1, 0]])
    assert np.allclose(modified_error(g.G, g.e, g.rho, p, Kh), np.r_[e1, vexW])
    assert np.allclose(plane_error(g.G, g.e, g.rho, p, K_HAT), np.r_[(H - np.eye(3)) @ m1, vexW])
    eps = nonmetric_error(g.G, g.e, g.rho, p, K_HAT)
    assert np.allclose(eps[:3], (H - np.eye(3)) @ m1 + g.rho * e1)
    r = 0.5 * vexW
    assert np.allclose(eps[3:], np.arcsin(np.linalg.norm(r)) * r / np.linalg.norm(r))  # tr(H) ≥ 1 here
    assert np.allclose(pose_error(g.R, g.t)[:3], g.t)
    assert np.allclose(so3_exp(pose_error(g.R, g.t)[3:]), g.R)


def test_registry_labels_the_oracle():
    assert set(CONTROL_ERRORS) == {"nonmetric", "modified", "plane", "pose"}
    assert [k for k, s in CONTROL_ERRORS.items() if s.oracle] == ["pose"]
    with pytest.raises(ValueError, match="oracle"):
        CONTROL_ERRORS["pose"].evaluate(normalise(np.eye(3), np.zeros(3), 0.0, [1.0, 2.0], K_HAT))


@pytest.mark.parametrize(
    ("G", "e", "rho", "p", "K", "match"),
    [
        (2 * np.eye(3), np.zeros(3), 0.0, [1.0, 2.0], K_HAT, "det"),
        (np.eye(2), np.zeros(3), 0.0, [1.0, 2.0], K_HAT, "G must have shape"),
        (np.eye(3), [np.nan, 0, 0], 0.0, [1.0, 2.0], K_HAT, "e must be finite"),
        (np.eye(3), np.zeros(3), np.inf, [1.0, 2.0], K_HAT, "rho_p"),
        (np.eye(3), np.zeros(3), 0.0, [1.0, 2.0, 1.0], K_HAT, "p_star"),
        (np.eye(3), np.zeros(3), 0.0, [1.0, 2.0], -np.eye(3), "K_hat"),
    ],
)
def test_bad_inputs_raise(G, e, rho, p, K, match):
    with pytest.raises(ValueError, match=match):
        nonmetric_error(G, e, rho, p, K)
    with pytest.raises(ValueError, match="rotation matrix"):
        pose_error(2 * np.eye(3), np.zeros(3))
