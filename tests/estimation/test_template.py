"""The template's polynomial bases and per-level precomputation (Template, PolyBasis)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dvs_core.estimation.bases import parallax_basis, surface_basis
from dvs_core.estimation.template import Template


def _image(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.uniform(0, 255, (240, 320)).astype(np.float32), (0, 0), 1.5)


def _template(**kw) -> Template:
    args = {"color": False, "levels": 3, "parallax_degree": 4, "surface_degree": 2, "max_pixels": None}
    return Template(_image(), (60, 40, 180, 150), **{**args, **kw})


@pytest.mark.parametrize("degree", [2, 4, 6])
def test_bases_are_orthonormal_over_the_template_and_the_parallax_basis_drops_the_plane(degree):
    t = _template()
    ys, xs = np.nonzero(t.mask)
    pn = t.to_normalised(np.stack([xs, ys], axis=1).astype(float))
    rho, surf = parallax_basis(pn, degree), surface_basis(pn, degree)
    assert rho.size == (degree + 1) * (degree + 2) // 2 - 3 and surf.size == rho.size + 3
    B, S = rho.values(pn), surf.values(pn)
    n = len(pn)
    assert np.abs(B.T @ B / n - np.eye(rho.size)).max() < 1e-9
    assert np.abs(S.T @ S / n - np.eye(surf.size)).max() < 1e-9
    assert np.allclose(S[:, 0], 1.0)  # the first gain function is the constant
    plane = np.c_[np.ones(n), pn]
    assert np.abs(plane.T @ B / n).max() < 1e-9  # plane gauge of (29)


def test_basis_gradients_are_the_derivatives_of_the_values():
    t = _template(parallax_degree=5)
    pn = np.random.default_rng(1).uniform(-1, 1, (500, 2))
    du, dv = t.rho_basis.gradients(pn)
    h = 1e-6
    for d, step in ((du, [h, 0.0]), (dv, [0.0, h])):
        fd = (t.rho_basis.values(pn + step) - t.rho_basis.values(pn - step)) / (2 * h)
        assert np.abs(d - fd).max() < 1e-6 * max(1.0, np.abs(fd).max())


def test_a_degenerate_template_is_refused():
    with pytest.raises(ValueError, match="degenerate"):
        Template(
            _image(),
            (10, 100, 300, 4),
            color=False,
            levels=1,
            parallax_degree=6,
            surface_degree=1,
            max_pixels=None,
        )


def test_levels_hold_the_bases_at_their_pixels_and_the_smoothed_levels_share_them():
    t = _template()
    assert [lv.index for lv in t.levels] == [0, 1, 2]
    lv0 = t.levels[0]
    assert len(lv0.sel) == t.n_pixels  # every template pixel at full resolution
    for lv in t.levels:
        assert np.allclose(lv.rho, t.rho_basis.values(lv.pn)) and np.allclose(lv.phi, t.surface.values(lv.pn))
        du, dv = t.rho_basis.gradients(lv.pn)
        assert np.allclose(lv.rho_du, du) and np.allclose(lv.rho_dv, dv)
        bw, bh = lv.box[2:]
        assert lv.rho_box.shape == (bw * bh, t.rho_basis.size) and np.allclose(lv.rho_box[lv.sel], lv.rho)
        # level pixels p_l = p_n·to_level + origin, and I* there is the pyramid level's value
        p = lv.pn * lv.to_level + lv.origin
        assert np.allclose(p, np.rint(p), atol=1e-9)
    blurred = t.levels_for_scale(0.5)
    assert blurred is t.levels_for_scale(0.5)  # cached
    for sharp, soft in zip(t.levels, blurred, strict=True):
        assert np.array_equal(sharp.sel, soft.sel) and np.shares_memory(soft.rho, sharp.rho)  # not recomputed
        assert soft.ref.std() < sharp.ref.std()


def test_max_pixels_keeps_the_strongest_gradients():
    t = _template(max_pixels=5000)
    lv0 = t.levels[0]
    assert len(lv0.sel) == 5000 and np.all(np.diff(lv0.sel) > 0)
    strength = np.abs(lv0.grad).sum(axis=(0, 2))
    full = _template().levels[0]
    all_strength = np.abs(full.grad).sum(axis=(0, 2))
    assert strength.min() >= np.sort(all_strength)[-5000] - 1e-3
    assert np.allclose(lv0.rho, t.rho_basis.values(lv0.pn))
