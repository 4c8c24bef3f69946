"""The two-core renderer draws the same images as the previous single-threaded one, from any thread,
in a forked child, and on one core.

"The same" against the previous renderer: its texel coordinates come from per-face affine coefficients
and its mip level from a series (renderer.py), the same quantities in another order of rounding, so the
unrounded images may differ in the last float32 bits (≤ 1e-3 grey is asserted; 4e-6 seen) and the 8-bit
images by at most 1 grey level, at most 0.01 grey RMS.  Depth and mask stay bit for bit."""

import multiprocessing
import threading
from concurrent.futures import ProcessPoolExecutor
from functools import partial

import numpy as np
import pytest

from dvs_core import parallel
from dvs_core.bench.previous import PreviousRenderer
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.world import Lighting, Renderer, Spot, make_scene

POSES = {  # rotation vector (deg), translation (m) relative to the reference pose
    "reference": ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    "moved": ([4.0, -3.0, 8.0], [0.05, -0.04, -0.04]),
    "oblique": ([25.0, -15.0, 40.0], [-0.2, 0.1, 0.3]),
    "grazing-near-plane": ([0.0, 70.0, 0.0], [-0.6, 0.0, 0.75]),  # faces straddle z = near
}
LIT = Lighting(ambient=0.6, diffuse=0.5, spot=Spot((0.05, 0.0, 0.0), 0.1, 0.8), gain=0.9, bias=5.0)


@pytest.fixture(scope="module")
def previous(saddle_renderer):
    return PreviousRenderer(saddle_renderer.scene, saddle_renderer.camera)


def assert_same(new, old, T, **kw) -> None:  # type: ignore[no-untyped-def]
    """``new`` and ``old`` render T to 1e-3 grey unrounded, to ≤ 1 grey max and ≤ 0.01 grey RMS in 8 bits."""
    a, b = new.render(T, quantise=False, **kw).image, old.render(T, quantise=False, **kw).image
    assert np.abs(a - b).max() <= 1e-3, kw
    a, b = new.render(T, **kw).image, old.render(T, **kw).image
    assert np.abs(a - b).max() <= 1 and np.sqrt(np.mean((a - b) ** 2)) <= 0.01, kw


@pytest.mark.parametrize("pose", list(POSES))
def test_same_images_depth_and_mask_as_the_previous_renderer(saddle_renderer, previous, T_ref, pose):
    rotvec, t = POSES[pose]
    T = T_ref @ make_pose(so3_exp(np.radians(rotvec)), t)
    for color in (False, True):
        for lighting in (None, LIT):
            assert_same(saddle_renderer, previous, T, color=color, lighting=lighting)
    new, old = saddle_renderer.render(T), previous.render(T)
    assert np.array_equal(new.depth, old.depth) and np.array_equal(new.mask, old.mask)
    assert 0 < new.mask.sum() < new.mask.size or pose == "grazing-near-plane"


def test_textures_of_any_size_give_the_previous_images(camera, T_moved):
    """Photographs of 300 and 427 texels (no power of two) take the general wrap-around path."""
    scene = make_scene("saddle", texture="chelsea", background_texture="rocket", background_tile=0.4)
    new, old = Renderer(scene, camera), PreviousRenderer(scene, camera)
    for color in (False, True):
        assert_same(new, old, T_moved, color=color)
    assert new.render(T_moved).image.std() > 10  # a textured image, not a constant one


def test_supersampled_images_are_the_previous_ones(saddle_renderer, T_moved):
    new = Renderer(saddle_renderer.scene, saddle_renderer.camera, supersample=2)
    old = PreviousRenderer(saddle_renderer.scene, saddle_renderer.camera, supersample=2)
    assert_same(new, old, T_moved)
    assert np.array_equal(new.render(T_moved).depth, old.render(T_moved).depth)


def test_one_core_draws_the_same_image(saddle_renderer, T_moved, helper_thread, monkeypatch):
    both = saddle_renderer.render(T_moved, color=True, quantise=False).image
    monkeypatch.setattr(parallel, "_POOL", None)  # what a one-core machine gets
    one = saddle_renderer.render(T_moved, color=True, quantise=False).image
    assert np.array_equal(both, one)


def test_concurrent_renders_from_several_threads(saddle_renderer, plane_renderer, T_ref, T_moved):
    """The demonstrator renders in its engine thread and in scripted-run threads at the same time."""
    jobs = [(saddle_renderer, T_moved), (plane_renderer, T_ref), (saddle_renderer, T_ref)]
    expected = [r.render(T, quantise=False).image for r, T in jobs]
    got: dict[int, list[np.ndarray]] = {}

    def work(i: int) -> None:
        r, T = jobs[i]
        got[i] = [r.render(T, quantise=False).image for _ in range(5)]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(jobs))]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    assert sorted(got) == list(range(len(jobs)))
    for i, images in got.items():
        assert all(np.array_equal(img, expected[i]) for img in images)


_INHERITED = {}  # what the forked child finds in its copy of the parent's memory


def _render_in_child() -> np.ndarray:
    return _INHERITED["renderer"].render(_INHERITED["T"]).image


def test_a_forked_child_renders_after_the_parent_did(saddle_renderer, T_moved):
    """``dvs sweep`` forks its workers; GNU OpenMP (numba's default parallel layer here) would abort them."""
    parent = saddle_renderer.render(T_moved).image
    _INHERITED.update(renderer=saddle_renderer, T=T_moved)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as pool:
        child = pool.submit(_render_in_child).result(timeout=120)
    assert np.array_equal(parent, child)


def test_the_bench_budget_names_every_kernel_of_a_frame(saddle_renderer, T_moved):
    """``dvs bench render``'s per-kernel table: the two two-part kernels of a noisy frame, in order."""
    from dvs_core.bench.render import kernel_budget

    noisy = partial(saddle_renderer.render, T_moved, noise_sigma=0.5, rng=np.random.default_rng(0))
    budget = kernel_budget(noisy, 3)
    assert list(budget) == ["other", "_faces", "_frame"]  # the faces' set-up, then every band start to end
    assert all(v > 0 for v in budget.values())
    assert budget["_frame"] > budget["_faces"]  # 77k pixels drawn vs 20k faces set up


def test_the_texture_pass_log2_series_is_libm_log2_to_3e_11():
    """The mip level's log2 (renderer._log2_row): exponent from the bits, series on the mantissa."""
    from dvs_core.world.renderer import _log2_row

    near_sqrt2 = np.sqrt(2.0) * np.array([1 - 1e-16, 1.0])  # either side of the series' switch to m/2
    x = np.concatenate([np.geomspace(1.0, 1e300, 20001), 2.0 ** np.arange(60), near_sqrt2])
    mant, out = np.empty_like(x), np.empty_like(x)
    _log2_row(x.copy().view(np.uint64), mant, mant.view(np.uint64), out, x.size)
    assert np.abs(out - np.log2(x)).max() < 3e-11  # the series' next term, (2/ln 2) s¹³/13 at s = 0.172
    assert np.array_equal(out[20001:20061], np.arange(60.0))  # powers of two exactly
