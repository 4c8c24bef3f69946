import numpy as np
import pytest

from dvs_core.world import Lighting, Spot


@pytest.fixture(scope="module")
def base(plane_renderer, T_ref):
    return plane_renderer.render(T_ref, color=True, quantise=False)


def test_gain_and_bias_act_as_stated(plane_renderer, T_ref, base):
    lit = plane_renderer.render(T_ref, color=True, quantise=False, lighting=Lighting(gain=0.6, bias=20.0))
    assert np.allclose(lit.image, 0.6 * base.image + 20.0, atol=1e-3)


def test_colour_gain_and_mixing_change_channels(plane_renderer, T_ref, base):
    light = Lighting(color_gain=(1.2, 1.0, 0.5))
    lit = plane_renderer.render(T_ref, color=True, quantise=False, lighting=light)
    assert np.allclose(lit.image, np.clip(base.image * [1.2, 1.0, 0.5], 0, 255), atol=1e-3)
    M = np.array([[0.8, 0.2, 0.0], [0.0, 1.0, 0.0], [0.1, 0.0, 0.9]])
    mixed = plane_renderer.render(T_ref, color=True, quantise=False, lighting=Lighting(color_mix=M))
    assert np.allclose(mixed.image, base.image @ M.T, atol=1e-3)


def test_spot_brightens_locally(plane_renderer, T_ref, base):
    spot = Spot(position=(0.1, -0.05, 0.0), radius=0.04, strength=0.8)
    lit = plane_renderer.render(T_ref, color=True, quantise=False, lighting=Lighting(spot=spot))
    ratio = lit.image.mean(axis=2) / np.maximum(base.image.mean(axis=2), 1.0)
    u, v = plane_renderer.camera.project([[0.1, -0.05, 1.0]])[0]  # spot centre in the image
    centre = ratio[round(v), round(u)]
    print(f"spot: gain {centre:.3f} at its centre, {ratio[20, 20]:.3f} far away")
    assert np.isclose(centre, 1.8, atol=0.02)
    assert np.isclose(ratio[20, 20], 1.0, atol=1e-3) and np.isclose(ratio[120, 60], 1.0, atol=1e-3)


def test_lambert_shading_follows_the_light_position(plane_renderer, T_ref, base):
    def rendered_ratio(position):
        light = Lighting(ambient=0.2, diffuse=0.8, kind="point", position=position)
        lit = plane_renderer.render(T_ref, color=True, quantise=False, lighting=light)
        return lit.image.mean(axis=2) / np.maximum(base.image.mean(axis=2), 1.0)

    left, right = rendered_ratio((-0.5, 0.0, -0.3)), rendered_ratio((0.5, 0.0, -0.3))
    mask = base.mask
    cols = np.arange(320)[None, :].repeat(240, 0)
    l_left = left[mask & (cols < 150)].mean() - left[mask & (cols > 170)].mean()
    l_right = right[mask & (cols < 150)].mean() - right[mask & (cols > 170)].mean()
    print(f"Lambert: left-minus-right brightness, light on the left {l_left:.3f}, on the right {l_right:.3f}")
    assert l_left > 0.02 and l_right < -0.02
    # the exact Lambert value at the image centre (normal −z, point (0, 0, 0)), light at (−0.5, 0, −0.3)
    n_dot_l = 0.3 / np.hypot(0.5, 0.3)
    assert np.isclose(left[120, 160], 0.2 + 0.8 * n_dot_l, atol=0.01)
    directional = Lighting(ambient=0.0, diffuse=1.0, kind="directional", direction=(0.0, 0.0, 1.0))
    head_on = plane_renderer.render(T_ref, color=True, quantise=False, lighting=directional)
    assert np.allclose(head_on.image[mask], base.image[mask], atol=1e-3)


def test_specular_highlight_is_additive(plane_renderer, T_ref):
    # gain 0.4 keeps texture + highlight below 255, so the 8-bit clipping cannot hide the added term
    light = Lighting(gain=0.4, specular=0.5, shininess=50.0, position=(0.0, 0.0, -1.0))
    lit = plane_renderer.render(T_ref, color=True, quantise=False, lighting=light)
    dim = plane_renderer.render(T_ref, color=True, quantise=False, lighting=Lighting(gain=0.4))
    extra = (lit.image - dim.image).mean(axis=2)
    assert np.isclose(extra[120, 160], 0.5 * 255, rtol=0.01) and extra[120, 40] < 0.5 * 255 * 0.5


def test_noise_sigma_and_quantisation(plane_renderer, T_ref):
    clean = plane_renderer.render(T_ref, quantise=False)
    noisy = plane_renderer.render(T_ref, quantise=False, noise_sigma=3.0, rng=np.random.default_rng(5))
    inner = (clean.image > 20) & (clean.image < 235)
    measured = (noisy.image - clean.image)[inner].std()
    print(f"noise: configured σ 3.0, measured {measured:.3f}")
    assert abs(measured - 3.0) < 0.05
    q = plane_renderer.render(T_ref, noise_sigma=3.0, rng=np.random.default_rng(5))
    assert np.array_equal(q.image, np.rint(q.image)) and q.image.min() >= 0 and q.image.max() <= 255
    assert np.allclose(q.image, np.clip(np.rint(noisy.image), 0, 255))


def test_bad_lighting_raises():
    with pytest.raises(ValueError, match="kind"):
        Lighting(kind="area")
    with pytest.raises(ValueError, match="radius"):
        Spot(radius=0.0)
    with pytest.raises(ValueError, match="3×3"):
        Lighting(color_mix=np.eye(2))
    with pytest.raises(ValueError, match="finite"):
        Lighting(gain=np.nan)


@pytest.mark.parametrize("colour_change", [False, True], ids=["grey-pyramid", "rgb-then-grey"])
def test_grey_is_the_grey_of_the_rgb_image_under_any_lighting(saddle_renderer, T_moved, colour_change):
    M = np.array([[0.7, 0.3, 0.0], [0.1, 0.9, 0.0], [0.0, 0.2, 0.8]])
    colour = {"color_gain": (1.1, 0.9, 0.7), "color_mix": M} if colour_change else {}
    light = Lighting(
        ambient=0.3, diffuse=0.7, position=(0.3, -0.2, -0.5), gain=0.9, bias=-5.0,
        spot=Spot((0.0, 0.1, 0.0), 0.05, 0.5), specular=0.2, **colour,
    )
    rgb = saddle_renderer.render(T_moved, lighting=light, color=True, quantise=False).image
    grey = saddle_renderer.render(T_moved, lighting=light, quantise=False).image
    inside = (rgb.min(axis=2) > 0) & (rgb.max(axis=2) < 255)  # clipping is not linear
    assert np.allclose(grey[inside], (rgb @ [0.299, 0.587, 0.114])[inside], atol=1e-2)



def test_a_placed_light_without_diffuse_shows_the_texture_as_is(saddle_renderer, T_moved):
    """The Fig. 2 scenario's light (placed, no diffuse part) takes the one-pass uniform path, and its image
    is the general lighting pass's (here with an identity colour mix, which changes nothing)."""
    placed = Lighting(position=(0.3, -0.5, -1.0), kind="directional", direction=(1.0, 0.0, 0.0))
    assert placed.is_uniform
    changed = [Lighting(diffuse=0.1), Lighting(ambient=0.9), Lighting(bias=1.0), Lighting(specular=0.1)]
    changed += [Lighting(color_gain=(1.0, 1.0, 0.9)), Lighting(color_mix=np.eye(3)), Lighting(spot=Spot())]
    assert not any(light.is_uniform for light in changed)
    for color in (False, True):
        a = saddle_renderer.render(T_moved, color=color, quantise=False, lighting=placed).image
        b = saddle_renderer.render(T_moved, color=color, quantise=False, lighting=changed[5]).image
        assert np.array_equal(a, b)
