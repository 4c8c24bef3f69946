"""The camera noise (dvs_core.world.noise): Gaussian of the asked σ, seeded by the caller's generator,
the same however the image is split between the threads, added, clipped and rounded as numpy would."""

import numpy as np
from scipy import stats

from dvs_core import parallel
from dvs_core.world.noise import finish, standard_normal


def test_the_noise_is_standard_normal():
    z = standard_normal(2026, 300_000)
    print(f"mean {z.mean():.5f}, std {z.std():.5f}, |z| > 3: {np.mean(np.abs(z) > 3):.5f}")
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    for k in (2.0, 3.0, 3.8):  # the tails, beyond the ziggurat's base layer at 3.65 too
        want = 2 * stats.norm.sf(k)
        assert abs(np.mean(np.abs(z) > k) - want) < 5 * np.sqrt(want / z.size), k
    other = standard_normal(2027, 300_000)
    assert abs(np.corrcoef(z, other)[0, 1]) < 0.01  # another seed, another draw


def test_finish_adds_clips_and_rounds_like_numpy(helper_thread, monkeypatch):
    rng = np.random.default_rng(1)
    image = rng.uniform(-20.0, 275.0, (48, 30, 3)).astype(np.float32)
    z = standard_normal(77, image.size).reshape(image.shape)
    want = np.rint(np.clip(image + (2.5 * z).astype(np.float32), 0.0, 255.0))
    got = image.copy()
    finish(got, 2.5, 77, True)
    np.testing.assert_array_equal(got, want)
    monkeypatch.setattr(parallel, "_POOL", None)  # one core: one part, the same noise
    one = image.copy()
    finish(one, 2.5, 77, True)
    np.testing.assert_array_equal(one, want)
    clean = image[..., 0].copy()
    finish(clean, 0.0, 77, False)  # no noise, no rounding: clipping only
    np.testing.assert_array_equal(clean, np.clip(image[..., 0], 0.0, 255.0))


def test_seeded_renders_repeat_and_frames_differ(saddle_renderer, T_moved):
    a = [saddle_renderer.render(T_moved, noise_sigma=2.0, rng=np.random.default_rng(4)).image for _ in "ab"]
    np.testing.assert_array_equal(a[0], a[1])
    rng = np.random.default_rng(4)
    first, second = (saddle_renderer.render(T_moved, noise_sigma=2.0, rng=rng).image for _ in range(2))
    np.testing.assert_array_equal(first, a[0])
    clean = saddle_renderer.render(T_moved, quantise=False).image
    d = (second - first)[(clean > 20) & (clean < 235)]
    assert abs(d.std() - 2.0 * np.sqrt(2.0)) < 0.1  # independent frames: the difference has σ√2 (+ rounding)
