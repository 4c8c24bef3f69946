"""The two-core renderer draws the same images as the previous single-threaded one, from any thread,
in a forked child, and on one core."""

import multiprocessing
import threading
from concurrent.futures import ProcessPoolExecutor
from functools import partial

import numpy as np
import pytest

from dvs_core.bench.previous import PreviousRenderer
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.world import Lighting, Renderer, Spot, make_scene, parallel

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


@pytest.mark.parametrize("pose", list(POSES))
def test_same_images_depth_and_mask_as_the_previous_renderer(saddle_renderer, previous, T_ref, pose):
    rotvec, t = POSES[pose]
    T = T_ref @ make_pose(so3_exp(np.radians(rotvec)), t)
    for color in (False, True):
        for lighting in (None, LIT):
            new = saddle_renderer.render(T, color=color, lighting=lighting, quantise=False)
            old = previous.render(T, color=color, lighting=lighting, quantise=False)
            assert np.array_equal(new.image, old.image), (pose, color, lighting)  # bit for bit
    assert np.array_equal(new.depth, old.depth) and np.array_equal(new.mask, old.mask)
    assert 0 < new.mask.sum() < new.mask.size or pose == "grazing-near-plane"


def test_textures_of_any_size_give_the_previous_images(camera, T_moved):
    """Photographs of 300 and 427 texels (no power of two) take the general wrap-around path."""
    scene = make_scene("saddle", texture="chelsea", background_texture="rocket", background_tile=0.4)
    new, old = Renderer(scene, camera), PreviousRenderer(scene, camera)
    for color in (False, True):
        a = new.render(T_moved, color=color, quantise=False)
        b = old.render(T_moved, color=color, quantise=False)
        assert np.array_equal(a.image, b.image), color
    assert a.image.std() > 10  # a textured image, not a constant one


def test_supersampled_images_are_the_previous_ones(saddle_renderer, T_moved):
    new = Renderer(saddle_renderer.scene, saddle_renderer.camera, supersample=2)
    old = PreviousRenderer(saddle_renderer.scene, saddle_renderer.camera, supersample=2)
    a, b = new.render(T_moved, quantise=False), old.render(T_moved, quantise=False)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.depth, b.depth)


def test_one_core_draws_the_same_image(saddle_renderer, T_moved, monkeypatch):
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
    """``dvs bench render``'s per-kernel table: the four two-part kernels of a noisy frame, in order."""
    from dvs_core.bench.render import kernel_budget

    noisy = partial(saddle_renderer.render, T_moved, noise_sigma=0.5, rng=np.random.default_rng(0))
    budget = kernel_budget(noisy, 3)
    assert list(budget) == ["other", "_setup", "_scan", "_texture", "_finish"]
    assert all(v > 0 for v in budget.values())
    assert budget["_texture"] > budget["_setup"]  # 77k pixels sampled vs 20k faces set up
